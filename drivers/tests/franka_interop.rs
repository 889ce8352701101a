//! Interop with real third-party Franka clients (PyPI), against our emulator:
//! pylibfranka 0.21.3 (libfranka 0.21.3, FCI v10) and panda-python 1.1.1 (libfranka 0.9.2, v5),
//! installed by `scripts/peers/franka/setup.sh` into `<repo>/.venv-franka`.
//!
//! libfranka always connects to port 1337 (1338 for the hand), so each test re-runs itself
//! inside a private network namespace (`unshare --net`, `lo` up) when it can; otherwise it
//! uses a loopback address of its own (127.77.x.y). If the venv is missing the tests FAIL,
//! unless `HRC_SKIP_INTEROP=1`, in which case they print "skipped: ..." and return.

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{AcceptVersion, Emulator, EmulatorConfig, EmulatorHandle};

const NETNS_ENV: &str = "HRC_FRANKA_NETNS";

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// The venv's python, or the reason it cannot be used.
fn venv_python(module: &str) -> Result<PathBuf, String> {
    let py = repo_root().join(".venv-franka/bin/python");
    if !py.exists() {
        return Err(format!(
            "{} is missing; run `bash scripts/peers/franka/setup.sh`",
            py.display()
        ));
    }
    let ok = Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        return Err(format!(
            "python module {module} is not installed in {}; run `bash scripts/peers/franka/setup.sh`",
            py.display()
        ));
    }
    Ok(py)
}

/// Returns the python to use, or `None` after printing "skipped" (only with HRC_SKIP_INTEROP=1).
fn require_peer(module: &str) -> Option<PathBuf> {
    match venv_python(module) {
        Ok(p) => Some(p),
        Err(why) => {
            if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
                println!("skipped: {why} (HRC_SKIP_INTEROP=1)");
                None
            } else {
                panic!("interop peer unavailable: {why}. Set HRC_SKIP_INTEROP=1 to skip.");
            }
        }
    }
}

fn unshare_works() -> bool {
    Command::new("unshare")
        .args(["--net", "true"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// Runs `test` in a private network namespace by re-executing this test binary there.
/// Returns `Some(ip)` when the caller should run the body itself (inside the namespace, or
/// with a private loopback address when namespaces are unavailable), `None` when the
/// re-executed child already ran it (and passed).
fn in_private_network(test: &str) -> Option<IpAddr> {
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        return Some(IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
    if !unshare_works() {
        let pid = std::process::id();
        let ip = Ipv4Addr::new(127, 77, (pid >> 8) as u8, (pid as u8).max(2));
        println!("note: unshare --net unavailable; using {ip} on the host loopback");
        return Some(IpAddr::V4(ip));
    }
    let exe = std::env::current_exe().expect("test binary path");
    let out = Command::new("unshare")
        .args([
            "--net",
            "--",
            "sh",
            "-c",
            "ip link set lo up && exec \"$@\"",
            "sh",
        ])
        .arg(exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, "1")
        .output()
        .expect("run test in namespace");
    print!("{}", String::from_utf8_lossy(&out.stdout));
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "{test} failed inside the network namespace"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("1 passed"),
        "{test}: the namespaced run did not execute the test"
    );
    None
}

fn start(ip: IpAddr, gripper: bool) -> EmulatorHandle {
    Emulator::start(EmulatorConfig {
        bind: ip,
        port: 1337,
        accept: AcceptVersion::Any,
        gripper: gripper.then(|| GripperServerConfig {
            port: 1338,
            state_rate_hz: 20.0,
            hand: HandConfig {
                object_width: Some(0.03),
                homing_speed: 0.2,
                ..HandConfig::default()
            },
        }),
        ..EmulatorConfig::default()
    })
    .expect("emulator binds 1337 (is another one running?)")
}

/// Runs a peer script with a hard timeout; returns (exit ok, stdout JSON line).
fn run_peer(py: &PathBuf, script: &str, args: &[&str]) -> (bool, serde_json::Value, String) {
    let path = repo_root().join("scripts/peers/franka").join(script);
    let mut child = Command::new(py)
        .arg(&path)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn python");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{script} hung for 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    use std::io::Read;
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut stdout);
    }
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut stderr);
    }
    println!("{script} {args:?}: {}", stdout.trim());
    let json = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or(serde_json::Value::Null);
    (status.success(), json, stderr)
}

fn torque_runs(module: &str, script: &str, test: &str) {
    let Some(py) = require_peer(module) else {
        return;
    };
    let Some(ip) = in_private_network(test) else {
        return;
    };
    let emu = start(ip, false);
    let host = ip.to_string();
    let (ok, json, err) = run_peer(&py, script, &[&host, "--cycles", "2000"]);
    assert!(ok, "{script}: clean run failed: {json} {err}");
    assert_eq!(json["result"], "finished");
    assert_eq!(json["cycles"], 2000);
    assert!(
        json["bad_setter"]
            .as_str()
            .unwrap_or_default()
            .contains("invalid argument"),
        "an invalid setter is rejected: {json}"
    );
    if script == "panda_py_torque.py" {
        assert!(
            json["load_model"]
                .as_str()
                .unwrap_or_default()
                .contains("error when loading model library"),
            "v5 LoadModelLibrary answers Error: {json}"
        );
    }
    assert_eq!(emu.stats.motions_finished.load(Ordering::Relaxed), 1);
    std::thread::sleep(Duration::from_millis(100));

    let (ok, json, err) = run_peer(
        &py,
        script,
        &[
            &host,
            "--cycles",
            "2000",
            "--stall-at",
            "200",
            "--stall-ms",
            "50",
        ],
    );
    assert!(
        ok,
        "{script}: stall run did not abort as expected: {json} {err}"
    );
    let msg = json["error"].as_str().unwrap_or_default();
    assert!(msg.contains("communication_constraints_violation"), "{msg}");
    assert!(
        json["recovered_mode"]
            .as_str()
            .unwrap_or_default()
            .contains("Idle"),
        "recovery returns to Idle: {json}"
    );
    assert!(emu.stats.reflexes.load(Ordering::Relaxed) >= 1);
    let reflex = emu.stats.last_reflex.lock().unwrap().clone();
    assert_eq!(
        reflex,
        vec!["communication_constraints_violation".to_owned()]
    );
}

#[test]
fn pylibfranka_v10_zero_torque_and_stall() {
    torque_runs(
        "pylibfranka",
        "pylibfranka_torque.py",
        "pylibfranka_v10_zero_torque_and_stall",
    );
}

#[test]
fn panda_python_v5_zero_torque_and_stall() {
    torque_runs(
        "panda_py",
        "panda_py_torque.py",
        "panda_python_v5_zero_torque_and_stall",
    );
}

#[test]
fn pylibfranka_gripper() {
    let Some(py) = require_peer("pylibfranka") else {
        return;
    };
    let Some(ip) = in_private_network("pylibfranka_gripper") else {
        return;
    };
    let _emu = start(ip, true);
    let (ok, json, err) = run_peer(
        &py,
        "pylibfranka_gripper.py",
        &[&ip.to_string(), "--object", "0.03"],
    );
    assert!(ok, "gripper run failed: {json} {err}");
    assert_eq!(json["server_version"], 3);
    assert_eq!(json["grasp"], true);
    assert_eq!(json["grasp_wrong"], false);
    assert_eq!(json["state"]["is_grasped"], true);
}

#[test]
fn pylibfranka_setters_and_model_from_our_urdf() {
    let Some(py) = require_peer("pylibfranka") else {
        return;
    };
    let Some(ip) = in_private_network("pylibfranka_setters_and_model_from_our_urdf") else {
        return;
    };
    let _emu = start(ip, false);
    let (ok, json, err) = run_peer(&py, "pylibfranka_model.py", &[&ip.to_string()]);
    assert!(ok, "model run failed: {json} {err}");
    assert!(
        json["bad_setter"]
            .as_str()
            .unwrap_or_default()
            .contains("invalid argument"),
        "{json}"
    );
    // Pinocchio inside libfranka, on our generated URDF, at the ready pose: the arm-only
    // gravity of the reference model (Pinocchio 4.1.0 on example-robot-data's URDF).
    let expected = [
        0.0,
        -1.7713755491348333,
        -0.6440003196651112,
        18.573590390949526,
        0.6338461854898332,
        1.6936847301040951,
        0.0,
    ];
    let g: Vec<f64> = json["gravity"]
        .as_array()
        .expect("gravity array")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    assert_eq!(g.len(), 7);
    for (j, (a, b)) in g.iter().zip(expected).enumerate() {
        assert!((a - b).abs() < 1e-3, "joint {j}: {a} vs {b}");
    }
}

#[test]
fn pylibfranka_joint_position_control_with_internal_impedance() {
    let Some(py) = require_peer("pylibfranka") else {
        return;
    };
    let Some(ip) = in_private_network("pylibfranka_joint_position_control_with_internal_impedance")
    else {
        return;
    };
    let emu = start(ip, false);
    let (ok, json, err) = run_peer(
        &py,
        "pylibfranka_joint_position.py",
        &[&ip.to_string(), "0.1"],
    );
    assert!(ok, "joint position run failed: {json} {err}");
    let q0 = json["q0"][6].as_f64().unwrap_or(f64::NAN);
    let q1 = json["q_end"][6].as_f64().unwrap_or(f64::NAN);
    assert!(
        (q1 - q0 - 0.1).abs() < 5e-3,
        "joint 7 moved {} rad",
        q1 - q0
    );
    assert_eq!(emu.stats.motions_finished.load(Ordering::Relaxed), 1);
}

#[test]
fn panda_python_gripper_with_concurrent_stop() {
    let Some(py) = require_peer("panda_py") else {
        return;
    };
    let Some(ip) = in_private_network("panda_python_gripper_with_concurrent_stop") else {
        return;
    };
    let _emu = start(ip, true);
    let (ok, json, err) = run_peer(
        &py,
        "pylibfranka_gripper.py",
        &[&ip.to_string(), "--object", "0.03", "--peer", "panda"],
    );
    assert!(ok, "panda-python gripper run failed: {json} {err}");
    assert_eq!(json["server_version"], 3);
    assert_eq!(json["stop"], true);
    assert!(
        json["stopped_move"]
            .as_str()
            .unwrap_or_default()
            .contains("aborted"),
        "{json}"
    );
}
