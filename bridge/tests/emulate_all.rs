//! `bridge emulate all --config FILE` in one process and `bridge run --config FILE` in this
//! one, as a user would run them in two terminals: the run connects to the emulated Sawyer and
//! Net F/T at the configuration's addresses, and the world's guiding hand moves the tool.
//!
//! Both tests are real time on two cores, so they run one at a time. A run stopped on a stale
//! input is run again (fresh emulators), loudly ("HOST STALL") and at most twice, only when its
//! own RT loop shows the host paused it: a missed period or a wake-up ≥ 10 ms late (seen in a
//! cold CI run: a 26.6 ms wake-up, the Net F/T emulator's stream 68 ms old).

#[path = "common/rerun.rs"]
mod rerun;

use std::io::BufRead as _;
use std::net::{TcpListener, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

use bridge::capture::pb;
use bridge::experiment::{RunOptions, RunReport, run};
use bridge::safety::StopReason;
use prost::Message as _;

fn free_udp() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_tcp() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Waits until `bridge emulate all` prints its banner (after every emulator is bound) and keeps
/// forwarding its stderr so it never blocks on a full pipe.
fn wait_until_serving(child: &mut Child) {
    let stderr = child.stderr.take().expect("stderr piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            eprintln!("{line}");
            if line.starts_with("emulate all (") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30))
        .expect("bridge emulate all printed its banner within 30 s");
}

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// An RT-loop wake-up this late (ms) means the host paused the bridge's threads.
const HOST_PAUSE_MS: f64 = 10.0;

/// Starts `bridge emulate all --config file` (stdout kept when `keep_stdout`), runs
/// `bridge run` on the same file for `seconds` into `capture` and stops the emulators; again
/// on a proven host pause (module docs). Returns the report and the emulators' stdout.
fn run_against_emulate_all(
    file: &std::path::Path,
    seconds: f64,
    capture: &std::path::Path,
    before_run: impl Fn(),
) -> (RunReport, String) {
    for attempt in 1..=3 {
        let mut emulators = Command::new(env!("CARGO_BIN_EXE_bridge"))
            .args(["emulate", "all", "--config"])
            .arg(file)
            .args(["--duration", "12"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("bridge emulate all starts");
        wait_until_serving(&mut emulators);
        before_run();
        let report = run(
            &bridge::config::load(file).unwrap(),
            RunOptions {
                seconds: Some(seconds),
                handle_signals: false,
                capture_path: Some(capture.to_path_buf()),
                command_line: "test".into(),
                ..RunOptions::default()
            },
        );
        let _ = emulators.kill();
        let out = emulators.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let report = report.expect("the run connects to the emulators");
        println!("{}", report.summary_text());
        let t = &report.timing;
        let late_ms = t.lateness.max_us / 1e3;
        let stale = matches!(report.stop_reason, Some(StopReason::StaleInput { .. }));
        if stale && (t.missed_periods > 0 || late_ms >= HOST_PAUSE_MS) && attempt < 3 {
            rerun::host_stall(
                "emulate_all",
                &format!(
                    "stopped on a stale input while the RT loop missed {} periods \
                     (latest wake-up {late_ms:.1} ms); attempt {} of 3",
                    t.missed_periods,
                    attempt + 1
                ),
            );
            continue;
        }
        return (report, stdout);
    }
    unreachable!("the loop returns")
}

#[test]
fn emulate_all_serves_a_transport_config_that_bridge_run_drives() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = std::env::temp_dir().join(format!("bridge-emulate-all-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = format!(
        r#"
[robot.sawyer]
address = "127.0.0.1:{sawyer}"

[sensors.netft]
transport = "udp"
address = "127.0.0.1"
rdt_port = {rdt}
tcp_port = {tcp}
http_port = {http}
rate_hz = 1000

[controller.transport]

[realtime]
period_ms = 20.0

[capture]
channels = ["cycles", "signals", "timing"]
"#,
        sawyer = free_udp(),
        rdt = free_udp(),
        tcp = free_tcp(),
        http = free_tcp(),
    );
    let file = dir.join("transport.toml");
    std::fs::write(&file, &text).unwrap();
    let capture = dir.join("run.mcap");
    let (report, _) = run_against_emulate_all(&file, 5.0, &capture, || {});
    assert_eq!(report.stop_reason, Some(StopReason::EndOfRun));
    assert!(report.cycles > 200, "{} cycles", report.cycles);

    // The hand gripped 1 s after the first command and walked: the tool followed it.
    let bytes = std::fs::read(&capture).unwrap();
    let mut positions = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/transport/signals" {
            let s = pb::Signals::decode(&m.data[..]).unwrap();
            let v = |k: &str| s.values.get(k).copied().unwrap_or(0.0);
            positions.push([v("position[0]"), v("position[1]"), v("position[2]")]);
        }
    }
    let (a, b) = (positions.first().unwrap(), positions.last().unwrap());
    let moved = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    println!(
        "the tool moved {:.1} mm in {} cycles",
        moved * 1e3,
        positions.len()
    );
    assert!(moved > 0.01, "the tool moved only {moved} m");
}

/// `bridge emulate all` with a handover configuration: the Franka (+ Hand) on the configured
/// address, the Awinda station on a pty linked at `sensors.mtw.port`, on the handover world;
/// `bridge run` calibrates the hand MTw, connects and reaches toward the operator's hand.
#[test]
fn emulate_all_serves_a_handover_config_that_bridge_run_drives() {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = std::env::temp_dir().join(format!("bridge-emulate-all-h-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("mtw-station");
    let shipped = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/handover-panda-emulated.toml"),
    )
    .unwrap();
    let (arm, hand) = (free_tcp(), free_tcp());
    let text = shipped
        .replace(
            "address = \"127.0.0.1\"",
            &format!("address = \"127.0.0.1:{arm}\"\ngripper_address = \"127.0.0.1:{hand}\""),
        )
        .replace(
            "\"/tmp/hrc-mtw-station\"",
            &format!("{:?}", link.display().to_string()),
        )
        // As in run_handover.rs: this shared VM delays the unpinned RT thread by several ms.
        .replace(
            "robot_state_max_age_cycles = 3.0",
            "robot_state_max_age_cycles = 15.0",
        );
    let file = dir.join("handover.toml");
    std::fs::write(&file, &text).unwrap();
    let capture = dir.join("run.mcap");
    let (report, stdout) = run_against_emulate_all(&file, 4.0, &capture, || {
        assert!(link.exists(), "no station pty at {}", link.display());
    });
    println!("{stdout}");
    assert_eq!(report.stop_reason, Some(StopReason::EndOfRun));
    assert!(report.cycles > 3000, "{} cycles", report.cycles);

    // The arm reached toward the operator's hand: the position error fell.
    let bytes = std::fs::read(&capture).unwrap();
    let mut errors = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/handover/cycle" {
            let c = pb::HandoverCycle::decode(&m.data[..]).unwrap();
            if c.controller_ran {
                errors.push(c.position_error_norm);
            }
        }
    }
    let (first, last) = (errors[0], *errors.last().unwrap());
    println!("position error {first:.3} m → {last:.3} m");
    assert!(
        last < 0.5 * first,
        "the arm approached the hand: {first} → {last}"
    );
}
