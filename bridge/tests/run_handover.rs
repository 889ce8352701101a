//! `bridge run` with `[robot.franka]`: paper A's handover closed loop against the in-process
//! Franka emulator (FCI on 127.0.0.1, own ports, with the Hand) and an in-process Awinda station
//! emulator on a pty (two MTws, the hand being the second).
//!
//! 1. A 9 s run: one cycle per robot state (1 kHz), every cycle captured; the pose error to the
//!    hand falls to the tolerance, the Hand grasps (request and result through the slots) and
//!    the arm heads for `q_place`; ‖σ‖ stays bounded, no reflex; the planned end damps the joints
//!    and finishes the motion, the emulator then reports the robot idle. Inspect and a bit-exact
//!    replay of the controller work on the capture; Foxglove's Python reader decodes every
//!    channel of it.
//! 2. The station goes silent mid-run: the handover HOLDS its reference (q* frozen) for as long
//!    as the hand orientation is between 100 ms and 1 s old, then safe-stops: joint damping
//!    within the torque-rate limit, motion finished, robot idle, exit code 3.
//! 3. The robot's state stream stalls (15 states lost): safe stop on the state budget, damping,
//!    finish, idle, no reflex.

mod python_reader;

#[path = "common/rerun.rs"]
mod rerun;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bridge::capture::{foxglove, pb};
use bridge::experiment::{RunOptions, RunReport, run};
use bridge::safety::{Input, StopReason};
use drivers::franka::faults::FaultConfig;
use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{Client, ClientConfig, Emulator, EmulatorConfig, EmulatorHandle};
use drivers::xsens::motion::{OrientationSource, Stationary};
use drivers::xsens::quat;
use drivers::xsens::station_emulator::{StationEmulator, StationEmulatorConfig};
use prost::Message as _;
use protocol::fci::RobotMode;

const HAND_MTW: u32 = 0x00B4_1001;

fn start_station(io: &tokio::runtime::Runtime) -> StationEmulator {
    let _guard = io.enter();
    let sources: Vec<Box<dyn OrientationSource>> = vec![
        Box::new(Stationary(quat::from_zyx(0.0, 0.0, 0.4))),
        Box::new(Stationary(quat::from_zyx(0.1, -0.2, 0.3))),
    ];
    StationEmulator::spawn(StationEmulatorConfig::with_mtws(2), sources, None).unwrap()
}

fn start_franka(faults: FaultConfig) -> EmulatorHandle {
    Emulator::start(EmulatorConfig {
        faults,
        port: 0,
        gripper: Some(GripperServerConfig {
            port: 0,
            hand: HandConfig {
                object_width: Some(0.03),
                ..HandConfig::default()
            },
            ..GripperServerConfig::default()
        }),
        ..EmulatorConfig::default()
    })
    .unwrap()
}

fn config(
    franka: &EmulatorHandle,
    station: &StationEmulator,
    robot_state_max_age_cycles: f64,
) -> bridge::config::LoadedConfig {
    let text = format!(
        r#"
[robot.franka]
address = "{arm}"
gripper = true
gripper_address = "{hand}"

[sensors.mtw]
port = "{port}"
mtws = 2
rate_hz = 100
hand_device_id = 0x{HAND_MTW:08X}
calibration_samples = 20

[controller.handover]

[safety]
# The shipped configs keep 3 robot cycles; this VM (2 cores shared with other builds) sometimes
# delays the unpinned, non-FIFO RT thread by several ms, so the test allows 15 (below the
# robot's own 20-missed-commands reflex). The check itself is exercised in safety/franka.rs.
robot_state_max_age_cycles = {robot_state_max_age_cycles}
imu_max_age_ms = 100.0
imu_stop_age_ms = 1000.0

[capture]
channels = ["cycles", "timing"]
"#,
        arm = franka.addr,
        hand = franka.gripper_addr.unwrap(),
        port = station.slave_path().display(),
    );
    bridge::config::LoadedConfig {
        path: "handover-test.toml".into(),
        config: bridge::config::parse("handover-test.toml", &text).unwrap(),
        text,
    }
}

fn read_capture(path: &std::path::Path) -> (Vec<pb::HandoverCycle>, Vec<pb::SafetyEvent>, usize) {
    let bytes = std::fs::read(path).unwrap();
    let (mut cycles, mut events, mut timing) = (Vec::new(), Vec::new(), 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/handover/cycle" => cycles.push(pb::HandoverCycle::decode(&m.data[..]).unwrap()),
            "/safety" => events.push(pb::SafetyEvent::decode(&m.data[..]).unwrap()),
            "/timing" => timing += 1,
            _ => {}
        }
    }
    (cycles, events, timing)
}

/// `bridge inspect` lists the handover channels; `bridge replay` re-runs the controller on the
/// recorded inputs and matches every compared output bit for bit.
fn inspect_and_replay(path: &std::path::Path, cycles: &[pb::HandoverCycle], events: usize) {
    let inspect = bridge::inspect::inspect_file(path).unwrap();
    let ch = inspect
        .channels
        .iter()
        .find(|c| c.topic == "/handover/cycle")
        .expect("inspect lists /handover/cycle");
    assert_eq!(ch.messages, cycles.len() as u64);
    assert_eq!(inspect.safety_events.len(), events);
    assert!(inspect.read_error.is_none());
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bridge"))
        .arg("replay")
        .arg(path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replay = bridge::experiment::replay::replay_file(path).unwrap();
    let ran = cycles.iter().filter(|c| c.controller_ran).count() as u64;
    assert!(replay.all_match(), "{}", replay.summary_text());
    assert_eq!(replay.compared, ran);
    assert_eq!(replay.missing_cycles, 0);
    // τ, q*, e, the three weight norms and six scalars per controller cycle.
    assert_eq!(replay.values_compared, ran * 29);
}

fn robot_mode_after(franka: &EmulatorHandle) -> RobotMode {
    let client = Client::connect(&franka.addr.to_string(), ClientConfig::default()).unwrap();
    client.state().robot_mode
}

fn print_report(what: &str, r: &RunReport) {
    println!(
        "{what}: {}\n  rt refusals: {:?}",
        r.summary_text(),
        r.rt_refusals
    );
}

/// The wire taps and the Foxglove poses: every FCI state answered arrived as a recorded datagram, every command sent
/// left as one, the station's serial line was recorded both ways, nothing dropped; the raw
/// channels hold exactly the counted frames.
fn check_taps(report: &RunReport) {
    let tap = |d: &str| {
        report
            .taps
            .iter()
            .find(|t| t.device == d)
            .unwrap_or_else(|| panic!("a {d} tap in {:?}", report.taps))
    };
    let (franka, mtw) = (tap("franka"), tap("mtw"));
    assert_eq!((franka.dropped, mtw.dropped), (0, 0), "{:?}", report.taps);
    assert!(franka.rx_frames >= report.cycles, "{franka:?}");
    assert!(franka.tx_frames >= report.commands_sent, "{franka:?}");
    assert!(mtw.rx_frames > 0 && mtw.tx_frames > 0, "{mtw:?}");
    let inspect = bridge::inspect::inspect_file(&report.capture_path).unwrap();
    for (topic, n) in [
        ("/raw/franka/rx", franka.rx_frames),
        ("/raw/franka/tx", franka.tx_frames),
        ("/raw/mtw/rx", mtw.rx_frames),
        ("/raw/mtw/tx", mtw.tx_frames),
    ] {
        let ch = inspect.channels.iter().find(|c| c.topic == topic);
        assert_eq!(ch.map(|c| c.messages), Some(n), "{topic}");
    }
    // Foxglove: the measured end-effector pose and its transform every 10th cycle.
    let poses = report
        .cycles
        .div_ceil(bridge::experiment::handover::record::POSE_EVERY_CYCLES);
    for topic in ["/panda/ee_pose", "/tf"] {
        let ch = inspect.channels.iter().find(|c| c.topic == topic);
        assert_eq!(ch.map(|c| c.messages), Some(poses), "{topic}");
    }
    // The first pose is the forward kinematics (TCP, the default ee_frame) of the first q.
    let bytes = std::fs::read(&report.capture_path).unwrap();
    let (mut q0, mut pose0) = (None, None);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/handover/cycle" if q0.is_none() => {
                q0 = Some(pb::HandoverCycle::decode(&m.data[..]).unwrap().q);
            }
            "/panda/ee_pose" if pose0.is_none() => {
                pose0 = Some(foxglove::PoseInFrame::decode(&m.data[..]).unwrap());
            }
            _ => {}
        }
    }
    let q = controllers::model::Joints::from_column_slice(&q0.unwrap());
    let x = controllers::model::panda::Panda::new(true)
        .pose(&q, controllers::model::panda::Frame::Tcp)
        .translation
        .vector;
    let p = pose0.unwrap().pose.unwrap().position.unwrap();
    assert!(
        (p.x - x[0]).abs() < 1e-12 && (p.y - x[1]).abs() < 1e-12 && (p.z - x[2]).abs() < 1e-12,
        "pose {p:?} vs FK {x:?}"
    );
}

/// Checks of every capture: counts, continuity, the damping stop and the finish.
fn check_common(
    report: &RunReport,
    cycles: &[pb::HandoverCycle],
    stop_torque_step: f64,
    max_lost: u64,
) {
    assert_eq!(cycles.len() as u64, report.cycles, "every cycle captured");
    assert_eq!(report.captured_cycles, report.cycles);
    assert_eq!(report.ring_drops, 0);
    check_taps(report);
    assert!(cycles.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    // One cycle per robot state: message ids advance by the recorded gaps.
    for w in cycles.windows(2) {
        assert_eq!(w[1].message_id - w[0].message_id, w[1].state_gap);
    }
    let (lost, span) = lost_states(cycles);
    assert_eq!(span, report.cycles + lost);
    // Lost: states the robot sent that the loop did not answer (it answers the newest after a
    // delay); the robot itself reflexes after 20 in a row.
    assert!(
        lost <= max_lost.max(span / 100),
        "at most {max_lost} or 1 % of the robot's states missed: {lost} of {span}"
    );
    // The stop: damping from the first non-running cycle, each step within the rate limit,
    // the last cycle carries the finish flag.
    let first_stop = cycles
        .iter()
        .position(|c| c.supervisor != "running")
        .expect("a stop");
    assert!(cycles[..first_stop].iter().all(|c| !c.finish));
    for w in cycles[first_stop - 1..].windows(2) {
        for j in 0..7 {
            let step = (w[1].sent_torque[j] - w[0].sent_torque[j]).abs();
            assert!(
                step <= stop_torque_step + 1e-9,
                "torque step {step} N·m at cycle {} joint {j}",
                w[1].cycle
            );
        }
    }
    for c in &cycles[first_stop..] {
        assert!(!c.controller_ran);
    }
    let last = cycles.last().unwrap();
    assert!(last.finish, "the motion is finished");
    assert_eq!(last.supervisor, "finished");
    let damped = cycles.len() - first_stop;
    let max_dq = last.dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "stop: {damped} damping cycles, final max |dq| {max_dq:.4} rad/s, final torque {:?}",
        last.sent_torque
    );
    assert!(
        max_dq < 0.02 || damped >= 1900,
        "damped to rest or timed out (2 s): {damped} cycles, |dq| {max_dq}"
    );
}

/// The robot's states the loop did not answer, and the span of message ids of the run.
fn lost_states(cycles: &[pb::HandoverCycle]) -> (u64, u64) {
    let lost: u64 = cycles.iter().skip(1).map(|c| c.state_gap - 1).sum();
    let span = match (cycles.first(), cycles.last()) {
        (Some(a), Some(b)) => b.message_id - a.message_id + 1,
        _ => 0,
    };
    (lost, span)
}

/// One phase's run: its emulator (for its counters), report and capture.
struct PhaseRun {
    franka: EmulatorHandle,
    report: RunReport,
    capture: std::path::PathBuf,
    cycles: Vec<pb::HandoverCycle>,
    events: Vec<pb::SafetyEvent>,
    timing: usize,
}

/// Runs `attempt` until its stop is `expected` (the reason, and where in the capture) with at
/// most `max_lost` (or 1 %) of the robot's states unanswered, at most 3 times. Another outcome is
/// retried, loudly and logged for CI (`HRC_RERUN_LOG`),
/// only when the capture shows the host disturbed the run (on this VM, 2 cores shared with other
/// builds): a gap of ≥ 8 ms between robot states up to the stop (the whole VM paused; the
/// emulated robot counts the pause as missed commands and from 20 ms reflexes like a real robot
/// would), or — with `fresh_imu`, a station that never goes silent — a hand orientation older
/// than 100 ms while running (the non-RT driver threads were starved). Either is a fault of the
/// machine, not of the loop under test; without such evidence the test fails at once.
fn with_host_retries(
    what: &str,
    fresh_imu: bool,
    max_lost: u64,
    expected: impl Fn(&StopReason, &[pb::HandoverCycle]) -> bool,
    attempt: impl Fn(u32) -> PhaseRun,
) -> PhaseRun {
    for n in 1..=3 {
        let r = attempt(n);
        print_report(what, &r.report);
        let reason = r.report.stop_reason.expect("a stop reason");
        let reflexes = r.franka.stats.reflexes.load(Ordering::Relaxed);
        let starved = r
            .cycles
            .iter()
            .filter(|c| c.supervisor == "running")
            .map(|c| c.imu_age_ns)
            .max()
            .unwrap_or(0);
        let imu_starved = fresh_imu && starved > 100_000_000;
        let (lost, span) = lost_states(&r.cycles);
        let lost_ok = lost <= max_lost.max(span / 100);
        if expected(&reason, &r.cycles) && reflexes == 0 && !imu_starved && lost_ok {
            return r;
        }
        let stop_at = r
            .cycles
            .iter()
            .position(|c| c.supervisor != "running")
            .unwrap_or(r.cycles.len());
        // Up to the stop, and the robot's own end of the motion (the last record) if it reflexed.
        let last = r.cycles.len().saturating_sub(usize::from(reflexes > 0));
        let pause_ms = r.cycles[..(stop_at + 1).min(r.cycles.len())]
            .iter()
            .chain(r.cycles.get(last..).unwrap_or_default())
            .map(|c| c.interval_ns)
            .max()
            .unwrap_or(0) as f64
            / 1e6;
        let reflex = r.franka.stats.last_reflex.lock().unwrap().clone();
        let evidence = format!(
            "longest state gap {pause_ms:.1} ms, oldest hand orientation while running {:.1} ms, \
             {lost} of {span} robot states unanswered",
            starved as f64 / 1e6
        );
        assert!(
            (pause_ms >= 8.0 || imu_starved) && n < 3,
            "{what}: stop {reason:?}, {reflexes} robot reflex(es) {reflex:?}; {evidence}"
        );
        rerun::host_stall(
            &format!("run_handover {what}"),
            &format!(
                "{what}: attempt {n} disturbed by the host ({evidence}; stop {reason:?}, robot reflex {reflex:?}); retrying"
            ),
        );
    }
    unreachable!("the loop returns or asserts")
}

#[test]
fn handover_closed_loop_tracks_the_hand_and_stops_safely_on_stale_inputs() {
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let dir = std::env::temp_dir().join(format!("bridge-run-handover-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // ---- 1. A planned 7 s run.
    let PhaseRun {
        franka,
        report,
        capture,
        cycles,
        events,
        timing,
    } = with_host_retries(
        "planned run",
        true,
        20,
        |r, _| *r == StopReason::EndOfRun,
        |n| {
            let franka = start_franka(FaultConfig::default());
            let station = start_station(&io);
            let loaded = config(&franka, &station, 15.0);
            let capture = dir.join(format!("run-{n}.mcap"));
            let opts = RunOptions {
                seconds: Some(7.0),
                handle_signals: false,
                capture_path: Some(capture.clone()),
                command_line: "test".into(),
                ..RunOptions::default()
            };
            let report = run(&loaded, opts).unwrap();
            let (cycles, events, timing) = read_capture(&capture);
            PhaseRun {
                franka,
                report,
                capture,
                cycles,
                events,
                timing,
            }
        },
    );
    assert_eq!(report.stop_reason, Some(StopReason::EndOfRun));
    assert_eq!(report.exit_code(), 0);
    check_common(&report, &cycles, 1.0, 20);
    assert!(timing >= 2);
    let running: Vec<&pb::HandoverCycle> = cycles
        .iter()
        .filter(|c| c.supervisor == "running")
        .collect();
    // 7 s at 1 kHz, clocked by the emulator's states (it re-anchors its ticks under load
    // rather than bursting, so fewer rather than more): within 15 %.
    let n = running.len() as f64;
    assert!(
        (5950.0..=7050.0).contains(&n),
        "≈ 7000 running cycles in 7 s at 1 kHz: {n}"
    );
    // Per-MTw orientation: both MTws, the configured one is the hand, near its calibration pose.
    let last_running = *running.last().unwrap();
    assert_eq!(last_running.mtws.len(), 2);
    let hand = last_running.mtws.iter().find(|m| m.hand).unwrap();
    assert_eq!(hand.device_id, HAND_MTW);
    assert_eq!(hand.quaternion.len(), 4);
    for (a, b) in hand.euler_rad.iter().zip(&last_running.imu_euler) {
        assert_eq!(a, b, "the hand's angles are the controller's input");
    }
    assert!(
        hand.euler_rad.iter().all(|a| a.abs() < 0.05),
        "a still hand stays at its calibration pose: {:?}",
        hand.euler_rad
    );
    // The controller ran every running cycle, reached toward the hand, σ bounded.
    assert!(
        running
            .iter()
            .all(|c| c.controller_ran && c.controller_fault.is_empty())
    );
    assert!(running.iter().filter(|c| c.imu_valid).count() as f64 > 0.95 * n);
    // Reach (eqs. 18–20): the pose error to the hand falls to the tolerance, held for the
    // 0.5 s dwell; then grasp (the emulated Hand closes on its 3 cm object: success) and place.
    let params = controllers::handover::HandoverParams::default();
    let e0 = running[0].position_error_norm;
    let max_sigma = running.iter().map(|c| c.sigma_norm).fold(0.0, f64::max);
    let mut transitions = Vec::new();
    for w in running.windows(2) {
        if w[1].phase != w[0].phase {
            transitions.push((w[1].phase.as_str(), w[1].cycle));
        }
    }
    let grasp_at = transitions
        .iter()
        .find(|t| t.0 == "grasp")
        .map(|t| t.1)
        .expect("the reach completed: a grasp");
    let at = |cycle: u64| running.iter().find(|c| c.cycle == cycle).unwrap();
    let grasp = at(grasp_at);
    let reach: Vec<&&pb::HandoverCycle> = running.iter().filter(|c| c.cycle < grasp_at).collect();
    let mid = reach[reach.len() / 2];
    let place_at = transitions
        .iter()
        .find(|t| t.0 == "place")
        .map(|t| t.1)
        .expect("the grasp succeeded: place");
    let placing: Vec<&&pb::HandoverCycle> = running
        .iter()
        .filter(|c| c.cycle >= place_at && c.phase == "place")
        .collect();
    let place_end = placing.last().unwrap();
    println!(
        "transitions {transitions:?}; position error {e0:.4} m → {:.4} m (mid-reach) → {:.4} m at the grasp (orientation {:.4} rad), max ‖σ‖ {max_sigma:.4}; placing: ‖q − q_place‖ {:.4} → {:.4} rad",
        mid.position_error_norm,
        grasp.position_error_norm,
        grasp.orientation_error_norm,
        placing[0].joint_error_norm,
        place_end.joint_error_norm,
    );
    assert!(mid.position_error_norm < 0.5 * e0, "approaching the hand");
    assert!(grasp.position_error_norm <= params.position_tolerance);
    assert!(grasp.orientation_error_norm <= params.orientation_tolerance);
    assert_eq!(grasp.gripper_request, "grasp");
    assert_eq!(grasp.gripper_seq, 1);
    assert!(
        running
            .iter()
            .filter(|c| !c.gripper_request.is_empty())
            .count()
            == 1,
        "one gripper command"
    );
    let success = at(place_at);
    assert_eq!(
        (
            success.gripper_feedback_seq,
            success.gripper_result.as_str()
        ),
        (1, "success"),
        "the Hand's result came back through the slot"
    );
    assert!(
        place_end.joint_error_norm < 0.5 * placing[0].joint_error_norm,
        "moving toward q_place"
    );
    assert!(
        max_sigma.is_finite() && max_sigma < 1.0,
        "‖σ‖ bounded: {max_sigma}"
    );
    inspect_and_replay(&capture, &cycles, events.len());
    // Foxglove's Python reader decodes every channel of the handover capture.
    if let Some(py) = python_reader::require_reader() {
        let topics = python_reader::check_every_channel(&py, &capture, 12);
        for topic in [
            "/handover/cycle",
            "/raw/franka/rx",
            "/raw/mtw/rx",
            "/panda/ee_pose",
        ] {
            assert!(topics.iter().any(|t| t == topic), "{topic}");
        }
    }
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].reason, "end_of_run");
    assert_eq!(events[0].action, "joint_damping_then_finish");
    // The robot saw one motion, finished, no reflex, and idles.
    assert_eq!(franka.stats.reflexes.load(Ordering::Relaxed), 0);
    assert_eq!(franka.stats.motions_finished.load(Ordering::Relaxed), 1);
    assert_eq!(robot_mode_after(&franka), RobotMode::Idle);

    // ---- 2. The station goes silent mid-run.
    let PhaseRun {
        franka,
        report,
        capture,
        cycles,
        events,
        ..
    } = with_host_retries(
        "silent station",
        false,
        20,
        |r, _| {
            matches!(
                r,
                StopReason::StaleInput {
                    input: Input::HandOrientation,
                    ..
                }
            )
        },
        |n| {
            let franka = start_franka(FaultConfig::default());
            let station = start_station(&io);
            let loaded = config(&franka, &station, 15.0);
            let capture = dir.join(format!("stale-{n}.mcap"));
            let stop = Arc::new(AtomicBool::new(false));
            let opts = RunOptions {
                seconds: None,
                stop: Arc::clone(&stop),
                handle_signals: false,
                capture_path: Some(capture.clone()),
                command_line: "test".into(),
            };
            let (done_tx, done_rx) = std::sync::mpsc::channel();
            let runner = std::thread::spawn(move || {
                let r = run(&loaded, opts);
                let _ = done_tx.send(());
                r
            });
            // Calibration (20 samples after the MTws joined) then a second of tracking.
            let t0 = std::time::Instant::now();
            while franka.stats.motions_started.load(Ordering::Relaxed) == 0 {
                assert!(
                    t0.elapsed() < Duration::from_secs(20),
                    "the motion never started"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
            std::thread::sleep(Duration::from_millis(1000));
            drop(station);
            if done_rx.recv_timeout(Duration::from_secs(10)).is_err() {
                stop.store(true, Ordering::SeqCst);
                panic!("the run did not stop after the station went silent");
            }
            let report = runner.join().unwrap().unwrap();
            let (cycles, events, timing) = read_capture(&capture);
            PhaseRun {
                franka,
                report,
                capture,
                cycles,
                events,
                timing,
            }
        },
    );
    let Some(StopReason::StaleInput { budget_ns, .. }) = report.stop_reason else {
        unreachable!("checked by with_host_retries")
    };
    assert_eq!(budget_ns, 1_000_000_000);
    assert_eq!(report.exit_code(), 3);
    check_common(&report, &cycles, 1.0, 20);
    // First the hold, then the stop.
    let reasons: Vec<&str> = events.iter().map(|e| e.reason.as_str()).collect();
    assert_eq!(reasons, ["imu_stale_hold", "stale_input"], "{events:?}");
    inspect_and_replay(&capture, &cycles, events.len());
    let held: Vec<&pb::HandoverCycle> = cycles
        .iter()
        .filter(|c| c.imu_hold && c.supervisor == "running")
        .collect();
    // Held from 100 ms to 1 s of IMU age: ≈ 900 robot cycles (wall-clock ages against a
    // robot-clocked loop: ± 25 %).
    println!("held {} cycles", held.len());
    assert!(
        (650..=1150).contains(&held.len()),
        "≈ 900 cycles of hold: {}",
        held.len()
    );
    assert!(held.iter().all(|c| c.controller_ran && !c.imu_valid));
    assert!(
        held.windows(2).all(|w| w[0].q_ref == w[1].q_ref),
        "the reference is held while the IMU is stale"
    );
    assert_eq!(franka.stats.reflexes.load(Ordering::Relaxed), 0);
    assert_eq!(franka.stats.motions_finished.load(Ordering::Relaxed), 1);
    assert_eq!(robot_mode_after(&franka), RobotMode::Idle);

    // ---- 3. The robot's state stream stalls for 15 ms (15 states lost): beyond the state
    // budget (8 cycles here), below the robot's own 20-missed-commands reflex.
    let PhaseRun {
        franka,
        report,
        cycles,
        events,
        ..
    } = with_host_retries(
        "stalled robot",
        true,
        40,
        // The injected stall, not an earlier host pause: 1.5 s into the motion.
        |r, cycles| {
            let at = cycles.iter().position(|c| c.supervisor != "running");
            matches!(
                r,
                StopReason::StaleInput {
                    input: Input::RobotState,
                    age_ns,
                    ..
                } if *age_ns >= 15_000_000
            ) && at.is_some_and(|i| (1300..=1600).contains(&i))
        },
        |n| {
            let franka = start_franka(FaultConfig {
                stall_after_ms: 1500,
                stall_ms: 15,
                only_in_motion: true,
                ..FaultConfig::default()
            });
            let station = start_station(&io);
            let loaded = config(&franka, &station, 8.0);
            let capture = dir.join(format!("stall-{n}.mcap"));
            let opts = RunOptions {
                seconds: Some(10.0),
                handle_signals: false,
                capture_path: Some(capture.clone()),
                command_line: "test".into(),
                ..RunOptions::default()
            };
            let report = run(&loaded, opts).unwrap();
            let (cycles, events, timing) = read_capture(&capture);
            PhaseRun {
                franka,
                report,
                capture,
                cycles,
                events,
                timing,
            }
        },
    );
    let Some(StopReason::StaleInput {
        age_ns, budget_ns, ..
    }) = report.stop_reason
    else {
        unreachable!("checked by with_host_retries")
    };
    assert_eq!(budget_ns, 8_000_000);
    assert!(age_ns >= 9_000_000, "{age_ns}");
    assert_eq!(report.exit_code(), 3);
    check_common(&report, &cycles, 1.0, 40);
    let first_stop = cycles
        .iter()
        .position(|c| c.supervisor != "running")
        .unwrap();
    assert!(cycles[first_stop].state_gap > 8);
    assert!(
        (1300..=1600).contains(&first_stop),
        "stopped at the stall, 1.5 s into the motion: cycle {first_stop}"
    );
    assert_eq!(events.len(), 1);
    assert_eq!(events[0].reason, "stale_input");
    assert_eq!(franka.stats.reflexes.load(Ordering::Relaxed), 0);
    assert_eq!(franka.stats.motions_finished.load(Ordering::Relaxed), 1);
    assert_eq!(robot_mode_after(&franka), RobotMode::Idle);
    let _ = std::fs::remove_dir_all(&dir);
}

fn shipped(name: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join(name)
}

#[test]
fn shipped_handover_configs_load_and_bad_fields_are_named() {
    for name in ["handover-panda.toml", "handover-panda-emulated.toml"] {
        let c = bridge::config::load(&shipped(name)).unwrap().config;
        let f = c.franka().expect("a Franka");
        assert!(f.gripper && f.rate_limit);
        assert_eq!(f.version, bridge::config::FrankaVersion::Auto);
        let m = c.sensors.mtw.as_ref().expect("an MTw station");
        assert_eq!((m.channel, m.mtws, m.rate_hz), (19, 1, Some(100)));
        // Paper A §VI defaults are kept unless overridden.
        let h = c.handover().unwrap();
        assert_eq!(h.nu, 0.6);
        assert_eq!(h.hand_position, [0.47, 0.18, 0.47]);
        assert_eq!(
            (c.safety.imu_max_age_ms, c.safety.imu_stop_age_ms),
            (100.0, 1000.0)
        );
        assert_eq!(c.safety.robot_state_max_age_cycles, 3.0);
        assert_eq!(c.safety.franka.torque_limit_nm[0], 87.0);
    }
    let good = std::fs::read_to_string(shipped("handover-panda-emulated.toml")).unwrap();
    let err = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        bridge::config::parse("bad.toml", &good.replace(from, to)).unwrap_err()
    };
    let e = err("version = \"auto\"", "version = 7");
    assert_eq!(e.field, "robot.franka.version");
    assert!(e.reason.contains("5, 10 or"), "{e}");
    let e = err("channel = 19", "channel = 30");
    assert_eq!(
        e.to_string(),
        "bad.toml: sensors.mtw.channel: the Awinda radio channel must be 11..=25, got 30"
    );
    let e = err("rate_hz = 100", "rate_hz = 150");
    assert_eq!(e.field, "sensors.mtw.rate_hz");
    let e = err("imu_stop_age_ms = 1000.0", "imu_stop_age_ms = 50.0");
    assert_eq!(e.field, "safety.imu_stop_age_ms");
    let e = err(
        "torque_rate_limit_nm_s = 1000.0",
        "torque_rate_limit_nm_s = 5000.0",
    );
    assert_eq!(e.field, "safety.franka.torque_rate_limit_nm_s");
    let e = err("[controller.handover]", "[controller.transport]");
    assert_eq!(e.field, "robot.franka");
    let e = err("calibration_samples = 100", "calibration_samples = 0");
    assert_eq!(e.field, "sensors.mtw.calibration_samples");
    let e = err("port = \"/tmp/hrc-mtw-station\"", "");
    assert!(e.reason.contains("port"), "{e}");
}

/// The hold is a hold, not a stop: while the hand orientation is older than 100 ms the
/// reference `q*` stays put even as the arm moves, and with fresh samples the reach resumes.
#[test]
fn stale_hand_orientation_holds_the_reference_and_fresh_samples_resume_the_reach() {
    use bridge::experiment::handover::cycle::{
        GripperCommand, HandSample, HandoverIo, HandoverLoop, MtwOrientation,
    };
    use bridge::rt::{latest_value, log_ring};
    use bridge::safety::franka::{FrankaLimits, FrankaSupervisor};
    use controllers::handover::{GripperFeedback, HandoverController, HandoverParams};
    use protocol::fci::{ControllerMode, RobotState};

    let (mut hand_w, hand_r) = latest_value::<HandSample>();
    let (gcmd_w, _gcmd_r) = latest_value::<GripperCommand>();
    let (_gres_w, gres_r) = latest_value::<GripperFeedback>();
    let (log_w, mut log_r) = log_ring(16);
    let mut io = HandoverIo {
        hand: hand_r,
        gripper_command: gcmd_w,
        gripper_result: gres_r,
        log: log_w,
        operator_stop: Arc::new(AtomicBool::new(false)),
    };
    let mut lp = HandoverLoop::new(
        HandoverController::new(HandoverParams::default()),
        FrankaSupervisor::new(FrankaLimits::from_config(
            &bridge::config::SafetyConfig::default(),
        )),
        None,
    );
    let mut state = RobotState {
        q: drivers::franka::physics::Q_READY,
        robot_mode: RobotMode::Move,
        controller_mode: ControllerMode::ExternalController,
        ..RobotState::default()
    };
    let sample = |t_ns| {
        let m = MtwOrientation {
            device_id: HAND_MTW,
            t_ns,
            euler_rad: [0.05, 0.0, 0.1],
            ..MtwOrientation::default()
        };
        let mut s = HandSample {
            hand: m,
            count: 1,
            ..HandSample::default()
        };
        s.mtws[0] = m;
        s
    };
    let ms = 1_000_000u64;
    let mut t = 1_000 * ms;
    let mut step = |lp: &mut HandoverLoop, state: &mut RobotState, t: u64| {
        state.message_id += 1;
        let out = io.cycle(lp, state, t);
        let r = log_r.pop().unwrap();
        // The emulator's decoupled joints (gravity compensated by the robot), 1 ms.
        const INERTIA: [f64; 7] = [0.53, 1.55, 0.98, 0.96, 0.2, 0.2, 0.05];
        for (j, inertia) in INERTIA.iter().enumerate() {
            state.dq[j] += (out.tau[j] - 0.5 * state.dq[j]) / inertia * 1e-3;
            state.q[j] += state.dq[j] * 1e-3;
        }
        (r.imu_hold, r.output.unwrap().diagnostics.q_ref, r.mode)
    };
    // Following: fresh samples every cycle.
    let mut last_ref = None;
    for _ in 0..50 {
        t += ms;
        hand_w.publish(t, sample(t));
        let (hold, q_ref, _) = step(&mut lp, &mut state, t);
        assert!(!hold);
        last_ref = Some(q_ref);
    }
    // Stale: no sample for 300 ms while the arm moves on; the reference stays.
    let stale_from = t;
    let mut held_ref = None;
    while t < stale_from + 300 * ms {
        t += ms;
        let (hold, q_ref, mode) = step(&mut lp, &mut state, t);
        assert!(
            matches!(mode, bridge::safety::franka::FrankaMode::Running),
            "a hold, not a stop"
        );
        // Older than the controller's imu_max_age (50 ms) the sample is no longer used, and
        // older than safety.imu_max_age_ms (100 ms) the bridge holds explicitly.
        assert_eq!(hold, t - stale_from > 100 * ms);
        if t - stale_from > 50 * ms {
            let h = *held_ref.get_or_insert(q_ref);
            assert_eq!(q_ref, h, "q* held");
        } else {
            assert_ne!(
                Some(q_ref),
                last_ref,
                "q* still follows the (valid) last sample"
            );
            last_ref = Some(q_ref);
        }
    }
    // Fresh again: the reach resumes from the arm's new configuration.
    t += ms;
    hand_w.publish(t, sample(t));
    let (hold, q_ref, _) = step(&mut lp, &mut state, t);
    assert!(!hold);
    assert_ne!(Some(q_ref), held_ref, "q* follows the hand again");
    assert_eq!(lp.stop_reason(), None);
}
