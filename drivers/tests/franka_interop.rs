//! Interop with real third-party Franka clients (PyPI), against our emulator:
//! pylibfranka 0.21.3 (libfranka 0.21.3, FCI v10) and panda-python 1.1.1 (libfranka 0.9.2, v5),
//! installed by `scripts/peers/franka/setup.sh` into `<repo>/.venv-franka`.
//!
//! franka-rs 0.4.0 (pure-Rust client, v10 with a v5 fallback) runs from the same venv.
//!
//! Each test runs inside a private network namespace (helpers in `common/`: libfranka always
//! uses port 1337). If the venv is missing the tests FAIL, unless `HRC_SKIP_INTEROP=1`, in which
//! case they print "skipped: ..." and return.

mod common;

use std::net::IpAddr;
use std::sync::atomic::Ordering;
use std::time::Duration;

use common::{in_private_network, require_peer, run_peer};
use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{AcceptVersion, Emulator, EmulatorConfig, EmulatorHandle};

fn start(ip: IpAddr, gripper: bool) -> EmulatorHandle {
    start_with(ip, gripper, AcceptVersion::Any, 0)
}

/// An emulator on `ip`:1337 accepting `accept`, recording the first `record` commands.
fn start_with(ip: IpAddr, gripper: bool, accept: AcceptVersion, record: usize) -> EmulatorHandle {
    Emulator::start(EmulatorConfig {
        bind: ip,
        port: 1337,
        accept,
        record_commands: record,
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

/// libfranka 0.9.2's own rate limiter (`Robot::control(cb, limit_rate, cutoff_frequency=1000)`,
/// so the low-pass filter is off) on a 5 Nm step on joint 1, as the robot received it.
#[test]
fn panda_python_v5_libfranka_rate_limiter_on_and_off() {
    let Some(py) = require_peer("panda_py") else {
        return;
    };
    let Some(ip) = in_private_network("panda_python_v5_libfranka_rate_limiter_on_and_off") else {
        return;
    };
    let host = ip.to_string();
    let step_at = 100usize;

    // Rate limiting on: 2000 callbacks; the robot receives 0, then a ramp of at most 1 Nm per
    // cycle up to 5 Nm (libfranka's kMaxTorqueRate = 1000 - 1e-3 Nm/s against state.tau_J_d),
    // then back down, and the motion finishes.
    let emu = start_with(ip, false, AcceptVersion::V5, 4000);
    let (ok, json, err) = run_peer(
        &py,
        "panda_py_rate_limit.py",
        &[&host, "--limit-rate", "on", "--cycles", "2000"],
    );
    assert!(ok, "rate limit on: {json} {err}");
    assert_eq!(json["result"], "finished", "{json}");
    assert_eq!(json["callbacks"], 2000);
    assert_eq!(emu.stats.motions_finished.load(Ordering::Relaxed), 1);
    assert_eq!(emu.stats.reflexes.load(Ordering::Relaxed), 0);
    let rx = emu.stats.received_commands();
    assert!(rx.len() >= 1900, "{} commands recorded", rx.len());
    assert!(rx.last().is_some_and(|c| c.finished));
    let tau1: Vec<f64> = rx.iter().map(|c| c.tau_j_d[0]).collect();
    let mut max_step = 0.0f64;
    for w in tau1.windows(2) {
        max_step = max_step.max((w[1] - w[0]).abs());
    }
    // Consecutive commands may be two cycles apart after a lost one; the bound is per cycle.
    for w in rx.windows(2) {
        let cycles = (w[1].message_id - w[0].message_id).max(1) as f64;
        let step = (w[1].tau_j_d[0] - w[0].tau_j_d[0]).abs();
        assert!(
            step <= cycles * (1.0 - 1e-6) + 1e-9,
            "{step} Nm over {cycles} cycles at message {}",
            w[1].message_id
        );
    }
    let peak = tau1.iter().cloned().fold(0.0, f64::max);
    assert!(
        (peak - 5.0).abs() < 1e-9,
        "the ramp reaches the 5 Nm step: {peak}"
    );
    let first_nonzero = tau1
        .iter()
        .position(|t| *t != 0.0)
        .expect("the step arrives");
    // The first command of the step is about 1 Nm (0.999999), never the step itself.
    assert!(
        (tau1[first_nonzero] - 0.999_999).abs() < 1e-6,
        "first step command {}",
        tau1[first_nonzero]
    );
    let ramp: Vec<f64> = tau1[first_nonzero..first_nonzero + 6].to_vec();
    println!("rate limit on: max step {max_step:.6} Nm/cycle, ramp {ramp:?}");
    assert!(max_step > 0.99 && max_step < 1.0, "{max_step}");
    assert!(
        tau1.iter()
            .skip(first_nonzero + 5)
            .take(20)
            .any(|t| *t == 5.0)
    );
    drop(emu);

    // Rate limiting off: the step arrives at once, above the robot's 1000 Nm/s
    // (1 Nm per cycle) torque-rate limit, so the robot aborts the motion with
    // controller_torque_discontinuity (Franka docs; spec 2.10) and libfranka raises it.
    let emu = start_with(ip, false, AcceptVersion::V5, 4000);
    let (ok, json, err) = run_peer(
        &py,
        "panda_py_rate_limit.py",
        &[&host, "--limit-rate", "off", "--cycles", "2000"],
    );
    assert!(ok, "rate limit off: {json} {err}");
    assert_eq!(json["result"], "control_exception", "{json}");
    let msg = json["error"].as_str().unwrap_or_default();
    assert!(msg.contains("controller_torque_discontinuity"), "{msg}");
    assert!(
        json["recovered_mode"]
            .as_str()
            .unwrap_or_default()
            .contains("Idle"),
        "{json}"
    );
    let callbacks = json["callbacks"].as_u64().unwrap_or(0);
    assert!(
        (step_at as u64..step_at as u64 + 25).contains(&callbacks),
        "libfranka stopped calling back soon after the step: {callbacks}"
    );
    assert_eq!(emu.stats.motions_finished.load(Ordering::Relaxed), 0);
    assert_eq!(emu.stats.reflexes.load(Ordering::Relaxed), 1);
    assert_eq!(
        *emu.stats.last_reflex.lock().unwrap(),
        vec!["controller_torque_discontinuity".to_owned()]
    );
    let rx = emu.stats.received_commands();
    let first_nonzero = rx
        .iter()
        .position(|c| c.tau_j_d[0] != 0.0)
        .expect("the step arrives");
    assert_eq!(rx[first_nonzero].tau_j_d[0], 5.0, "the whole step at once");
    assert!(first_nonzero > 0 && rx[first_nonzero - 1].tau_j_d[0] == 0.0);
    assert_eq!(
        rx.len(),
        first_nonzero + 1,
        "nothing is accepted after the aborting command"
    );
}

/// franka-rs 0.4.0 against a v5-only robot: its v10 Connect is rejected (with version 5), it
/// reconnects as v5, reads a state, and runs its 1 kHz joint target loop (its own joint
/// impedance torques) holding the pose and nudging joint 7, then stops with Move Success.
#[test]
fn franka_rs_v10_to_v5_fallback_connects_and_holds() {
    let Some(py) = require_peer("franka") else {
        return;
    };
    let Some(ip) = in_private_network("franka_rs_v10_to_v5_fallback_connects_and_holds") else {
        return;
    };
    // The peer holds for 1.5 s of wall time; the emulator's robot clock skips the ticks a host
    // pause swallowed (it re-anchors), so a short count with a late tick that explains it is a
    // proven host stall: rerun (at most 3 attempts, each logged for CI).
    let mut attempt = 1;
    let (emu, json) = loop {
        let emu = start_with(ip, false, AcceptVersion::V5, 10_000);
        let (ok, json, err) = run_peer(
            &py,
            "franka_rs_hold.py",
            &[&ip.to_string(), "--hold-s", "1.5", "--dq7", "0.02"],
        );
        assert!(ok, "franka-rs run failed: {json} {err}");
        let m = *emu.stats.last_motion.lock().unwrap();
        let late_ms = emu.stats.tick_lateness_max_us.load(Ordering::Relaxed) / 1000;
        let short = 1400u64.saturating_sub(m.cycles);
        if short == 0 || attempt == 3 || late_ms < short {
            break (emu, json);
        }
        common::rerun::host_stall(
            "franka_interop franka_rs_v10_to_v5_fallback_connects_and_holds",
            &format!(
                "{} cycles of 1400, an emulator tick woke {late_ms} ms late; attempt {} of 3",
                m.cycles,
                attempt + 1
            ),
        );
        drop(emu);
        attempt += 1;
    };
    assert_eq!(json["fci_version"], 5, "{json}");
    assert_eq!(json["result"], "finished");
    assert_eq!(json["mode_during"], "move");
    assert_eq!(json["final_mode"], "idle");
    // The v10 attempt was refused, the v5 one accepted.
    assert_eq!(emu.stats.rejected.load(Ordering::Relaxed), 1);
    assert_eq!(emu.stats.connections.load(Ordering::Relaxed), 1);
    assert_eq!(emu.stats.motions_finished.load(Ordering::Relaxed), 1);
    assert_eq!(emu.stats.reflexes.load(Ordering::Relaxed), 0);
    let m = *emu.stats.last_motion.lock().unwrap();
    println!("franka-rs motion: {m:?}");
    assert!(m.cycles >= 1400, "held for about 1.5 s: {m:?}");
    assert!(m.commands_received * 100 >= m.cycles * 95, "{m:?}");
    // Holding: the joints stay where they were, joint 7 follows the 0.02 rad nudge.
    let q0 = &json["first_state"]["q"];
    let q1 = &json["q_end"];
    for j in 0..6 {
        let d = q1[j].as_f64().unwrap_or(f64::NAN) - q0[j].as_f64().unwrap_or(f64::NAN);
        assert!(d.abs() < 5e-3, "joint {} drifted {d} rad", j + 1);
    }
    let d7 = json["dq7_moved"].as_f64().unwrap_or(f64::NAN);
    assert!((d7 - 0.02).abs() < 5e-3, "joint 7 moved {d7} rad");
    // Its torques are continuous: no command stepped by more than 1 Nm.
    let rx = emu.stats.received_commands();
    assert!(!rx.is_empty());
    for w in rx.windows(2) {
        for j in 0..7 {
            assert!((w[1].tau_j_d[j] - w[0].tau_j_d[j]).abs() <= 1.0 + 1e-6);
        }
    }
}
