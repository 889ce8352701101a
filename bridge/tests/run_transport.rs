//! `bridge run` closed loop against in-process emulators on ephemeral ports: every cycle is
//! captured, an applied force makes the Sawyer move, and stopping the F/T emulator triggers the
//! safe stop within its budget with the robot's velocity ramped to zero.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use bridge::capture::pb;
use bridge::experiment::{RunOptions, run};
use bridge::safety::{Input, StopReason};
use drivers::netft::{NetFtEmulator, NetFtEmulatorConfig, SharedWrench};
use drivers::sawyer::{SawyerEmulator, SawyerEmulatorConfig};
use prost::Message as _;

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[test]
fn transport_closed_loop_captures_every_cycle_and_stops_safely_on_a_stalled_sensor() {
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let force = SharedWrench::new([0.0; 6]);
    let (robot, mut netft) = io.block_on(async {
        let robot = SawyerEmulator::start(SawyerEmulatorConfig::default())
            .await
            .unwrap();
        let netft = NetFtEmulator::start(NetFtEmulatorConfig::default(), Box::new(force.clone()))
            .await
            .unwrap();
        (robot, netft)
    });
    let text = format!(
        r#"
[robot.sawyer]
address = "{robot}"
joint_state_rate_hz = 100

[sensors.netft]
transport = "udp"
address = "127.0.0.1"
rdt_port = {rdt}
tcp_port = {tcp}
http_port = {http}
bias_on_start = false

[controller.transport]

[realtime]
period_ms = 20.0

[capture]
channels = ["cycles", "signals", "timing"]
"#,
        robot = robot.addr(),
        rdt = netft.rdt_addr().port(),
        tcp = netft.tcp_addr().port(),
        http = netft.http_addr().port(),
    );
    let config = bridge::config::parse("test.toml", &text).unwrap();
    let loaded = bridge::config::LoadedConfig {
        path: "test.toml".into(),
        text,
        config,
    };
    let dir = std::env::temp_dir().join(format!("bridge-run-transport-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let capture = dir.join("run.mcap");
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

    // Settle without force, then push the handle along x.
    std::thread::sleep(Duration::from_millis(800));
    let still = norm(&robot.measure().velocity);
    force.set([3.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // The emulated world has no contact compliance (the force does not drop as the arm
    // yields), so a held push integrates up to the velocity limit: push briefly (1 N above
    // paper B's F_l0 = 2 N dead band; the one-side SMC response is bang-bang, so its duration,
    // not its size, sets the speed reached: 80 ms keeps a push stretched by this VM's jitter
    // far from the supervisor's velocity limit), then let go.
    std::thread::sleep(Duration::from_millis(80));
    println!(
        "still {still} rad/s, pushed {} rad/s",
        norm(&robot.measure().velocity)
    );
    let moving = norm(&robot.measure().velocity);
    assert!(
        moving > 0.01 && moving > 2.0 * still,
        "a 3 N push should move the arm: {still} rad/s before, {moving} rad/s after"
    );

    force.set([0.0; 6]);
    std::thread::sleep(Duration::from_millis(600));
    assert!(
        done_rx.try_recv().is_err(),
        "the run must still be going after the push"
    );

    // Stall the sensor: the F/T emulator goes silent.
    netft.shutdown();
    let stalled_at = bridge::rt::monotonic_ns();
    if done_rx.recv_timeout(Duration::from_secs(5)).is_err() {
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        panic!("the run did not stop after the F/T sensor stalled");
    }
    let report = runner.join().unwrap().unwrap();
    println!("{}", report.summary_text());

    let Some(StopReason::StaleInput {
        input: Input::ForceTorque,
        budget_ns,
        ..
    }) = report.stop_reason
    else {
        panic!("expected a stale F/T stop, got {:?}", report.stop_reason);
    };
    assert_eq!(budget_ns, 50_000_000);
    let detected = report.stop_mono_ns.unwrap() - stalled_at;
    // Budget (50 ms) + one 20 ms period + scheduling slack on a loaded machine.
    assert!(
        detected <= 100_000_000,
        "stall detected after {} ms",
        detected as f64 / 1e6
    );
    assert_eq!(report.exit_code(), 3);

    // The robot's velocity ramps to zero and it holds once commands stop.
    std::thread::sleep(Duration::from_millis(400));
    assert!(
        norm(&robot.measure().velocity) < 1e-3,
        "robot still moving: {:?}",
        robot.measure().velocity
    );
    assert!(
        robot.holding(),
        "robot should hold after its command timeout"
    );

    // The capture has every cycle, the safety event, and the ramp.
    let bytes = std::fs::read(&capture).unwrap();
    let mut cycles = Vec::new();
    let mut events = Vec::new();
    let mut timing = 0;
    let mut run_info = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/transport/cycle" => cycles.push(pb::TransportCycle::decode(&m.data[..]).unwrap()),
            "/safety" => events.push(pb::SafetyEvent::decode(&m.data[..]).unwrap()),
            "/timing" => timing += 1,
            "/run_info" => run_info = Some(pb::RunInfo::decode(&m.data[..]).unwrap()),
            _ => {}
        }
    }
    assert_eq!(
        cycles.len() as u64,
        report.cycles,
        "every cycle in the capture"
    );
    assert_eq!(report.ring_drops, 0);
    assert!(
        report.cycles > 80,
        "about 50 cycles per second: {}",
        report.cycles
    );
    assert!(cycles.windows(2).all(|w| w[1].cycle == w[0].cycle + 1));
    assert!(timing >= 2);
    assert!(run_info.unwrap().config_toml.contains("[robot.sawyer]"));
    assert_eq!(events.len(), 1);
    assert_eq!(events[0].reason, "stale_input");

    let first_stop = cycles
        .iter()
        .position(|c| c.supervisor != "running")
        .unwrap();
    let t0 = cycles[first_stop].monotonic_ns;
    let pushed = &cycles[first_stop - 1];
    assert!(
        norm(&pushed.sent_command) > 0.01,
        "commanding before the stop"
    );
    let mut prev = norm(&pushed.sent_command);
    let mut zero_at = None;
    for (k, c) in cycles[first_stop..].iter().enumerate() {
        assert!(!c.controller_ran);
        if c.sent_command.is_empty() {
            assert!(zero_at.is_some(), "silence only after the zero command");
            continue;
        }
        let n = norm(&c.sent_command);
        assert!(n <= prev + 1e-12, "ramp is monotone");
        prev = n;
        if n == 0.0 {
            zero_at.get_or_insert((k, c.monotonic_ns));
        }
    }
    // The ramp is computed per cycle on the 20 ms grid: zero within 0.2 s means within 10
    // cycles of the first stopping cycle. Wall-clock time between those cycles also carries
    // this VM's wake-up jitter, so it is printed, not asserted.
    let (zero_cycles, zero_ns) = zero_at.expect("ramp reached zero");
    println!(
        "ramp reached zero {zero_cycles} cycles ({:.1} ms wall) after the stop",
        (zero_ns - t0) as f64 / 1e6
    );
    assert!(
        zero_cycles <= 10,
        "zero after {zero_cycles} cycles of 20 ms"
    );
    let _ = std::fs::remove_dir_all(&dir);
    drop(robot);
    drop(netft);
}

#[test]
fn robot_estop_during_the_run_is_a_safety_stop_with_exit_code_3() {
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let (robot, netft) = io.block_on(async {
        let robot = SawyerEmulator::start(SawyerEmulatorConfig::default())
            .await
            .unwrap();
        let netft = NetFtEmulator::start(
            NetFtEmulatorConfig::default(),
            Box::new(SharedWrench::new([0.0; 6])),
        )
        .await
        .unwrap();
        (robot, netft)
    });
    let text = format!(
        "[robot.sawyer]\naddress = \"{}\"\n[sensors.netft]\ntransport = \"udp\"\naddress = \"127.0.0.1\"\nrdt_port = {}\ntcp_port = {}\nhttp_port = {}\n[controller.transport]\n[capture]\nchannels = [\"cycles\"]\n",
        robot.addr(),
        netft.rdt_addr().port(),
        netft.tcp_addr().port(),
        netft.http_addr().port(),
    );
    let loaded = bridge::config::LoadedConfig {
        path: "estop.toml".into(),
        config: bridge::config::parse("estop.toml", &text).unwrap(),
        text,
    };
    let capture = std::env::temp_dir().join(format!("bridge-estop-{}.mcap", std::process::id()));
    let opts = RunOptions {
        seconds: Some(5.0),
        handle_signals: false,
        capture_path: Some(capture.clone()),
        ..RunOptions::default()
    };
    let runner = std::thread::spawn(move || run(&loaded, opts));
    std::thread::sleep(Duration::from_millis(600));
    robot.press_estop();
    let report = runner.join().unwrap().unwrap();
    assert_eq!(report.stop_reason, Some(StopReason::RobotEstop));
    assert_eq!(report.exit_code(), 3);
    assert!(
        report.cycles < 100,
        "stopped long before the 5 s end: {}",
        report.cycles
    );
    assert_eq!(report.safety_events, 1);
    let _ = std::fs::remove_file(&capture);
    drop(netft);
}
