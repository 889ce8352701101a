//! Paper A's ergonomic handover (§VI) closed loop over the real wires on localhost, through
//! `bridge demo handover` (the emulated world, the Franka emulator with the Hand, the Awinda
//! station emulator on a pty and `bridge run` in this process): wire coverage — one object,
//! serial garbage, and a 30 ms FCI stall → reflex → recovery. Paper A's outcomes (the four
//! objects, ‖σ‖, ρ̂) and the other faults are asserted in virtual time
//! (`scenario_handover_virtual.rs`), where this host cannot interfere. Each test prints the
//! summary table and the figures drawn from the capture.
//!
//! The runs are real time and share the machine's two cores, so they run one at a time. As in
//! `run_handover.rs`, the robot-state budget is 15 cycles instead of the shipped 3 (this VM
//! sometimes delays the unpinned RT thread by several ms; the check itself is exercised in
//! safety/franka.rs). A nominal run stopped on a stale robot state is run once more only if its
//! capture shows the host paused the loop (a gap of ≥ 8 ms between robot states), at most
//! three times; so is a nominal run that missed an outcome while the host paused it ≥ 50 ms
//! (seen in a cold CI run: a 96 ms pause, and the MTw estimate 5.7° off the true hand after it).

use std::sync::Mutex;

#[path = "common/out_dir.rs"]
mod out_dir;

#[path = "common/rerun.rs"]
mod rerun;

use out_dir::OutDir;

use bridge::experiment::handover::demo::{
    HandoverDemoOptions, HandoverDemoReport, HandoverFault, handover,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn plot(
    capture: &std::path::Path,
    out: &std::path::Path,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    Ok(bridge::plot::plot_file(capture, &out.join("figures"))?
        .figures
        .into_iter()
        .map(|(path, _, _)| path)
        .collect())
}

/// Largest gap between consecutive robot states up to and including the stop (ms); with
/// `whole_run`, over every cycle.
fn longest_state_gap_ms(path: &std::path::Path, whole_run: bool) -> f64 {
    use prost::Message as _;
    let bytes = std::fs::read(path).unwrap();
    let mut worst = 0u64;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/handover/cycle" {
            let c = bridge::capture::pb::HandoverCycle::decode(&m.data[..]).unwrap();
            worst = worst.max(c.interval_ns);
            if c.supervisor != "running" && !whole_run {
                break;
            }
        }
    }
    worst as f64 / 1e6
}

/// Runs the scenario; the output directory goes with the report (removed if the test passes).
fn run(name: &str, opts: HandoverDemoOptions) -> (HandoverDemoReport, OutDir) {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = OutDir::new(&format!("bridge-handover-{name}"));
    let out = dir.path().to_path_buf();
    let once = || {
        let report = handover(&HandoverDemoOptions {
            out: out.clone(),
            handle_signals: false,
            state_budget_cycles: Some(15.0),
            plot: Some(plot),
            ..opts.clone()
        })
        .expect("the demo must run");
        println!("{}\n{}", report.run_summary, report.table());
        println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
        report
    };
    // At most three attempts, a retry only on a host pause proven by the capture.
    for attempt in 1..=3 {
        let report = once();
        if !report.stop_reason.contains("stale_input") {
            // Outcomes missed in a run the host paused for ≥ 50 ms (the MTw estimate and the
            // world lose that time too): once more, at most three attempts, loudly.
            let gap = longest_state_gap_ms(&report.capture, true);
            if report.passed() || opts.fault.is_some() || gap < 50.0 || attempt == 3 {
                return (report, dir);
            }
            rerun::host_stall(
                &format!("scenario_handover {name}"),
                &format!(
                    "outcomes missed in a run paused {gap:.1} ms by the host; running once more"
                ),
            );
            continue;
        }
        let gap = longest_state_gap_ms(&report.capture, false);
        assert!(
            gap >= 8.0 && attempt < 3,
            "stopped on a stale input (attempt {attempt}, longest state gap {gap:.1} ms)"
        );
        rerun::host_stall(
            &format!("scenario_handover {name}"),
            &format!("the robot state went stale for {gap:.1} ms; running once more"),
        );
    }
    unreachable!("the loop returns or asserts")
}

/// One object handed over, placed and returned over the real wires (FCI UDP/TCP, the Hand's
/// TCP, the station's pty): wire coverage. The four objects, the FCI loss, the IMU unplug and
/// paper A's outcomes are asserted in virtual time (`scenario_handover_virtual.rs`).
#[test]
fn one_object_is_handed_over_placed_and_returned_over_the_real_wires() {
    let (r, _out) = run(
        "nominal",
        HandoverDemoOptions {
            objects: 1,
            seconds: 40.0,
            ..HandoverDemoOptions::default()
        },
    );
    let f = &r.figures;
    assert_eq!(f.objects.len(), 1);
    let o = &f.objects[0];
    assert!(o.grasped && o.released && o.returned, "{o:?}");
    assert_eq!(f.reflexes, 0);
    // Paper A figs. 4 and 5 were drawn from the capture.
    assert_eq!(r.plots.len(), 2, "{:?}", r.plots);
    for p in &r.plots {
        assert!(
            std::fs::metadata(p).unwrap().len() > 1000,
            "{}",
            p.display()
        );
    }
}

/// 200 bytes of line noise on the station's serial line while the hand turns: the station
/// driver resynchronises on the next preamble and counts exactly the injected bytes as skipped
/// (its link counters in the run report), and the handover completes.
#[test]
fn garbage_on_the_serial_line_is_resynchronised_and_counted() {
    let (r, _out) = run(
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
    let o = &f.objects[0];
    assert!(o.grasped && o.released && o.returned, "{o:?}");
}

/// The robot's state stream (and so the bridge's commands) stalls 30 ms into the motion: the
/// robot counts 20 missed commands and reflexes (communication_constraints_violation); the run
/// reports it (exit 3, on /safety) and damps. The robot keeps the reflex for a new connection:
/// a new run is refused until `bridge recover` sends AutomaticErrorRecovery; then a new run
/// works (it ends before the emulator's per-connection stall would come again).
#[test]
fn a_30_ms_command_stall_is_a_robot_reflex_and_after_recovery_a_new_run_works() {
    use std::sync::atomic::Ordering;

    use bridge::config::RobotConfig;
    use bridge::experiment::handover::demo::{
        HANDOVER_CONFIG, handover_world_config, start_handover_emulators,
    };
    use bridge::experiment::{RunOptions, run};
    use bridge::safety::StopReason;
    use drivers::franka::faults::FaultConfig;

    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = std::env::temp_dir().join(format!("bridge-handover-stall-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut loaded = bridge::config::LoadedConfig {
        path: "configs/handover-panda-emulated.toml".into(),
        text: HANDOVER_CONFIG.into(),
        config: bridge::config::parse("handover.toml", HANDOVER_CONFIG).unwrap(),
    };
    let params = loaded.config.handover().unwrap().clone();
    let world = handover_world_config(&params, 1, 11).unwrap();
    let emu = {
        let _guard = io.enter();
        start_handover_emulators(
            &loaded.config,
            world,
            FaultConfig {
                stall_after_ms: 1500,
                stall_ms: 30,
                only_in_motion: true,
                ..FaultConfig::default()
            },
            true,
        )
        .unwrap()
    };
    if let RobotConfig::Franka(f) = &mut loaded.config.robot {
        f.address = emu.franka.addr.to_string();
        f.gripper_address = emu.franka.gripper_addr.map(|a| a.to_string());
    }
    if let Some(m) = &mut loaded.config.sensors.mtw {
        m.port = emu.station.slave_path().display().to_string();
    }
    // Above the robot's own 20 missed commands, so the robot's reflex is what the run sees.
    loaded.config.safety.robot_state_max_age_cycles = 25.0;
    let opts = |name: &str, seconds: f64| RunOptions {
        seconds: Some(seconds),
        handle_signals: false,
        capture_path: Some(dir.join(name)),
        command_line: "test".into(),
        ..RunOptions::default()
    };

    let stalled = run(&loaded, opts("stall.mcap", 6.0)).unwrap();
    println!("{}", stalled.summary_text());
    assert!(
        matches!(stalled.stop_reason, Some(StopReason::RobotReflex { .. })),
        "{:?}",
        stalled.stop_reason
    );
    assert_eq!(stalled.exit_code(), 3);
    assert_eq!(emu.franka.stats.reflexes.load(Ordering::Relaxed), 1);
    let reflex = emu.franka.stats.last_reflex.lock().unwrap().clone();
    assert_eq!(reflex, ["communication_constraints_violation"]);
    let inspect = bridge::inspect::inspect_file(&stalled.capture_path).unwrap();
    let reasons: Vec<&str> = inspect
        .safety_events
        .iter()
        .map(|e| e.reason.as_str())
        .collect();
    assert!(reasons.contains(&"reflex"), "{reasons:?}");

    // Before the recovery the robot refuses: a new run does not start.
    let refused = run(&loaded, opts("refused.mcap", 1.0));
    let err = format!(
        "{:#}",
        refused.expect_err("a robot in reflex refuses the run")
    );
    assert!(err.contains("not idle"), "{err}");

    // Let the emulator notice the closed connection before the next client (one at a time).
    std::thread::sleep(std::time::Duration::from_millis(200));
    let rec = bridge::recover_cmd::recover(&loaded.config).unwrap();
    println!("{}", rec.summary_text());
    assert_eq!(rec.mode_before, "Reflex");
    assert!(rec.recovery_sent && rec.recovered(), "{rec:?}");

    // After the recovery a new run works (ending before 1.5 s of motion).
    std::thread::sleep(std::time::Duration::from_millis(200));
    let again = run(&loaded, opts("again.mcap", 0.8)).unwrap();
    println!("{}", again.summary_text());
    assert_eq!(again.stop_reason, Some(StopReason::EndOfRun));
    assert_eq!(again.exit_code(), 0);
    assert_eq!(emu.franka.stats.reflexes.load(Ordering::Relaxed), 1);
    assert_eq!(emu.franka.stats.motions_finished.load(Ordering::Relaxed), 1);
    drop(emu);
    let _ = std::fs::remove_dir_all(&dir);
}
