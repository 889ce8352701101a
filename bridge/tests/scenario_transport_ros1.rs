//! Issue 15 item 5c: paper B's experiment 1 closed loop over ROS 1, through `bridge demo
//! transport` with `configs/transport-sawyer-ros1-emulated.toml`: Debian's real `rosmaster` on
//! 127.0.0.1:11311 in a private network namespace (`unshare(CLONE_NEWNET)` on this test's
//! thread, loopback up; every thread of the run is created from it and shares it), the ROS 1
//! Sawyer emulator (`SawyerRos1Emulator`, the world as physics) registered there, the Net F/T
//! emulator on RDT, and `bridge run` with `transport = "ros1"`. Outcomes as in the UDP
//! real-wire scenario (`scenario_transport.rs`): the tool follows the hand and the run ends on
//! its planned stop; the capture holds the ROS traffic (`/raw/sawyer`) and `bridge replay`
//! reproduces every cycle bit for bit.
//!
//! Without ROS 1 (`bash scripts/peers/ros1/setup.sh`) or without root for the namespace the
//! test FAILS with the reason, unless `HRC_SKIP_INTEROP=1`: then it prints `skipped: why`.
//! Nominal runs use 250 ms input budgets and run again on a proven host stall, loudly, as the
//! UDP scenario does (see its module docs).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "common/out_dir.rs"]
mod out_dir;

#[path = "common/rerun.rs"]
mod rerun;

use out_dir::OutDir;

use bridge::experiment::transport::demo::{DemoOptions, DemoReport, transport};

/// Input-age budget of the nominal runs (ms), as in `scenario_transport.rs`.
const NOMINAL_STALE_BUDGET_MS: f64 = 250.0;

/// The master of `configs/transport-sawyer-ros1-emulated.toml`.
const MASTER_PORT: u16 = 11311;

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Why ROS 1 cannot be used here, if it cannot.
fn ros_missing() -> Option<String> {
    (!std::path::Path::new("/usr/bin/rosmaster").exists()).then(|| {
        "Debian's rosmaster is not installed (run `bash scripts/peers/ros1/setup.sh`)".to_owned()
    })
}

/// Fails with `why`, or prints `skipped: why` when HRC_SKIP_INTEROP=1.
fn unavailable(why: &str) {
    if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
        rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
    } else {
        panic!("{why}; set HRC_SKIP_INTEROP=1 to skip the interop tests explicitly");
    }
}

/// A child process killed (by its own pid) when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts Debian's rosmaster on 127.0.0.1:[`MASTER_PORT`] and waits until it accepts.
fn start_master(home: &std::path::Path) -> Proc {
    let master = format!("http://127.0.0.1:{MASTER_PORT}/");
    let child = Command::new("/usr/bin/rosmaster")
        .args(["--core", "-p", &MASTER_PORT.to_string()])
        .env("ROS_IP", "127.0.0.1")
        .env("ROS_MASTER_URI", &master)
        .env("ROS_HOME", home)
        .env("ROS_LOG_DIR", home.join("log"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn rosmaster");
    let p = Proc(child);
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", MASTER_PORT)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "rosmaster did not come up"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    p
}

/// Runs `body` on a thread in a fresh network namespace with a rosmaster; `None` when that
/// cannot be set up here (the reason already reported).
fn with_ros<T: Send + 'static>(body: impl FnOnce() -> T + Send + 'static) -> Option<T> {
    if let Some(why) = ros_missing() {
        unavailable(&why);
        return None;
    }
    let h = std::thread::spawn(move || {
        // SAFETY: unshare only changes this thread's network namespace.
        if unsafe { libc::unshare(libc::CLONE_NEWNET) } != 0 {
            return Err(format!(
                "unshare(CLONE_NEWNET) failed: {} (needs root)",
                std::io::Error::last_os_error()
            ));
        }
        let up = Command::new("ip")
            .args(["link", "set", "lo", "up"])
            .status();
        if !matches!(up, Ok(s) if s.success()) {
            return Err(format!("`ip link set lo up` failed: {up:?}"));
        }
        let home = std::env::temp_dir().join(format!("hrc-ros1-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&home).map_err(|e| format!("ros home: {e}"))?;
        let _master = start_master(&home);
        Ok(body())
    });
    match h.join() {
        Ok(Ok(v)) => Some(v),
        Ok(Err(why)) => {
            unavailable(&why);
            None
        }
        Err(e) => std::panic::resume_unwind(e),
    }
}

/// One run of the scenario over ROS 1, again on a proven host stall (at most 3 in all).
fn run(out: PathBuf, seconds: f64) -> DemoReport {
    let once = || {
        let report = transport(&DemoOptions {
            experiment: 1,
            config: Some(repo_root().join("configs/transport-sawyer-ros1-emulated.toml")),
            seconds: Some(seconds),
            out: out.clone(),
            progress: true,
            handle_signals: false,
            stale_budget_ms: Some(NOMINAL_STALE_BUDGET_MS),
            ..DemoOptions::default()
        })
        .expect("the demo must run");
        println!("{}", report.table());
        println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
        report
    };
    let mut report = once();
    for attempt in 2..=3 {
        let Some(stall) = report.host_pause() else {
            break;
        };
        rerun::host_stall(
            "scenario_transport_ros1 exp1",
            &format!("{stall}; attempt {attempt} of 3"),
        );
        report = once();
    }
    report
}

#[test]
fn experiment_1_closes_the_loop_over_ros1_through_a_real_rosmaster() {
    let dir = OutDir::new("bridge-scenario-ros1-exp1");
    let out = dir.path().to_path_buf();
    let seconds = 30.0;
    let Some(r) = with_ros(move || run(out, seconds)) else {
        return;
    };
    for name in ["tool follows the hand", "run ends without a fault"] {
        let o = r
            .outcomes
            .iter()
            .find(|o| o.name == name)
            .unwrap_or_else(|| panic!("no outcome {name:?}"));
        assert!(o.pass, "{o:#?}");
    }
    assert!(
        r.figures.held_s > seconds - 2.0,
        "held only {} s",
        r.figures.held_s
    );
    assert!(
        r.figures.max_yaw_dev_deg.is_none(),
        "yaw is free in experiment 1"
    );

    // The ROS traffic (XML-RPC and TCPROS both ways) is in the capture.
    let info = bridge::inspect::inspect_file(&r.capture).expect("inspect the capture");
    let sawyer = info
        .taps
        .iter()
        .find(|t| t.device == "sawyer")
        .unwrap_or_else(|| panic!("no sawyer tap in {:?}", info.taps));
    assert!(
        sawyer.rx_frames > 100 && sawyer.tx_frames > 100,
        "ROS traffic recorded: {sawyer:?}"
    );
    let run_info = info.run_info.expect("run info");
    assert!(
        run_info
            .config_path
            .ends_with("transport-sawyer-ros1-emulated.toml"),
        "{run_info:?}"
    );

    // `bridge replay` reproduces the controller's every cycle from the capture.
    let replay = bridge::experiment::replay::replay_file(&r.capture).expect("replay the capture");
    assert!(replay.all_match(), "{replay:#?}");
    assert_eq!(replay.missing_cycles, 0, "{replay:#?}");
    assert!(replay.compared > 1000, "{replay:#?}");
}
