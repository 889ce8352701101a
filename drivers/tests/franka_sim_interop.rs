//! Our FCI client and gripper client against a real third-party robot simulator:
//! franka-sim 1.1.7 (MuJoCo, FCI v10 only, gripper protocol v3), installed by
//! `scripts/peers/franka-sim/setup.sh` into `<repo>/.venv-franka-sim` and started by
//! `scripts/peers/franka-sim/serve.py` bound to 127.0.0.1 inside a private network namespace
//! (franka-sim always uses ports 1337/1338). It ignores SIGTERM, so it is stopped by its PID with
//! SIGKILL. A missing venv FAILS the tests unless `HRC_SKIP_INTEROP=1` ("skipped: ...").

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{IpAddr, TcpListener, UdpSocket};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{FRANKA_SIM, PeerServer, in_private_network, repo_root, require_peer_in};
use drivers::franka::gripper_client::Gripper;
use drivers::franka::{Client, ClientConfig, ClientError, VersionChoice};
use protocol::fci::{RobotMode, RobotState, STATE_MAX_SIZE, Version};

/// Starts franka-sim on `ip` and waits until its arm port is bound.
fn start_sim(ip: IpAddr, enforce_comm_constraints: bool, object_width: Option<f64>) -> PeerServer {
    let py = repo_root().join(FRANKA_SIM.dir).join("bin/python");
    let script = repo_root().join("scripts/peers/franka-sim/serve.py");
    let mut cmd = Command::new(py);
    cmd.arg(script).arg(ip.to_string());
    if enforce_comm_constraints {
        cmd.arg("--enforce-comm-constraints");
    }
    if let Some(w) = object_width {
        cmd.args(["--object-width", &w.to_string()]);
    }
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn franka-sim");
    let stdout = child.stdout.take().expect("stdout");
    let server = PeerServer { child };
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.starts_with("listening") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("franka-sim binds 1337 within 60 s");
    server
}

fn client_config() -> ClientConfig {
    ClientConfig {
        version: VersionChoice::V10,
        // franka-sim initialises MuJoCo after binding; Connect waits in the backlog meanwhile.
        tcp_timeout: Duration::from_secs(20),
        ..ClientConfig::default()
    }
}

/// Runs up to `cycles` zero-torque cycles, sleeping `stall` at cycle `stall_at`.
fn zero_torque(
    client: &mut Client,
    cycles: usize,
    stall_at: Option<usize>,
    stall: Duration,
) -> Result<usize, ClientError> {
    let mut ctl = client.start_torque_control()?;
    for k in 0..cycles {
        ctl.recv_state()?;
        if stall_at == Some(k) {
            std::thread::sleep(stall);
        }
        ctl.send_torques(&[0.0; 7])?;
    }
    ctl.recv_state()?;
    ctl.finish()?;
    Ok(cycles)
}

#[test]
fn our_client_v10_zero_torque_against_franka_sim() {
    if require_peer_in(FRANKA_SIM, "franka_sim").is_none() {
        return;
    }
    let Some(ip) = in_private_network("our_client_v10_zero_torque_against_franka_sim") else {
        return;
    };
    let sim = start_sim(ip, false, None);
    println!("franka-sim pid {}", sim.pid());
    let mut c = Client::connect(&ip.to_string(), client_config()).expect("connects to franka-sim");
    assert_eq!(c.version(), Version::V10);
    let urdf = c.urdf().expect("v10 fetches the robot model").to_owned();
    assert!(
        urdf.contains("<robot name=\"fr3\"") && urdf.contains("position_based_velocity_limits"),
        "franka-sim serves its FR3 URDF"
    );
    let s = c.read_once().expect("state").clone();
    assert_eq!(s.robot_mode, RobotMode::Idle);
    // franka-sim 1.1.7 never sets O_ddP_O (robot_state.py keeps its [0, 0, 0] default); the
    // real robot sends (0, 0, -9.81). Our client takes the state as it comes.
    assert_eq!(s.o_ddp_o, [0.0; 3]);
    assert!(s.q.iter().all(|v| v.is_finite()));
    let n = zero_torque(&mut c, 2000, None, Duration::ZERO).expect("2000 cycles and finish");
    assert_eq!(n, 2000);
    let st = c.stats().clone();
    println!(
        "franka-sim zero torque: {} states, {} lost, {} skipped, {} sent, {} late, client p50/p99 {}/{} µs",
        st.states_received,
        st.states_lost,
        st.states_skipped,
        st.commands_sent,
        st.commands_late,
        st.latency_percentile_us(0.5),
        st.latency_percentile_us(0.99)
    );
    assert!(st.commands_sent >= 2000);
    assert_eq!(st.states_out_of_order, 0);
    let s = c.read_once().expect("state after finish");
    assert_eq!(s.robot_mode, RobotMode::Idle);
    drop(sim);
}

#[test]
fn franka_sim_comm_constraints_stall_is_reported_by_our_client() {
    if require_peer_in(FRANKA_SIM, "franka_sim").is_none() {
        return;
    }
    let Some(ip) =
        in_private_network("franka_sim_comm_constraints_stall_is_reported_by_our_client")
    else {
        return;
    };
    let sim = start_sim(ip, true, None);
    let mut c = Client::connect(&ip.to_string(), client_config()).expect("connects");
    let r = zero_torque(&mut c, 2000, Some(200), Duration::from_millis(50));
    match r {
        Err(ClientError::MotionAborted { status, errors }) => {
            println!("franka-sim abort: {status} {errors:?}");
            assert!(
                errors
                    .iter()
                    .any(|e| e == "communication_constraints_violation"),
                "{status} {errors:?}"
            );
        }
        other => panic!("expected communication_constraints_violation, got {other:?}"),
    }
    c.automatic_error_recovery().expect("recovery");
    std::thread::sleep(Duration::from_millis(20));
    let s = c.read_once().expect("state");
    assert_eq!(s.robot_mode, RobotMode::Idle);
    // And a new motion runs after recovery.
    assert_eq!(
        zero_torque(&mut c, 200, None, Duration::ZERO).expect("after recovery"),
        200
    );
    drop(sim);
}

#[test]
fn our_gripper_client_against_franka_sim() {
    if require_peer_in(FRANKA_SIM, "franka_sim").is_none() {
        return;
    }
    let Some(ip) = in_private_network("our_gripper_client_against_franka_sim") else {
        return;
    };
    let sim = start_sim(ip, false, Some(0.03));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let addr = format!("{ip}:1338");
        let mut g = None;
        // The gripper server starts after MuJoCo is up.
        for _ in 0..200 {
            if let Ok(x) = Gripper::connect(&addr).await {
                g = Some(x);
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let g = g.expect("gripper connects");
        assert_eq!(g.server_version(), 3);
        assert!(g.homing().await.expect("homing"));
        let s = g.read_once().await.expect("state");
        println!("franka-sim hand after homing: {s:?}");
        assert!(s.max_width > 0.07, "{s:?}");
        assert!(g.grasp(0.03, 0.1, 40.0, 0.005, 0.005).await.expect("grasp"));
        tokio::time::sleep(Duration::from_millis(100)).await;
        let s = g.read_once().await.expect("state");
        println!("franka-sim hand after grasp: {s:?}");
        assert!(s.is_grasped, "{s:?}");
        assert!((s.width - 0.03).abs() < 3e-3, "{s:?}");
        // A grasp at the wrong width fails (the object is 30 mm).
        assert!(g.move_to(0.08, 0.2).await.expect("open"));
        assert!(!g.grasp(0.06, 0.1, 40.0, 0.005, 0.005).await.expect("grasp"));
    });
    drop(sim);
}

/// A v5 robot that answers every request after Connect the way franka-sim 1.1.7 does: the
/// status byte padded to 4 bytes, or (for the second request) a reply with no payload at all.
fn padding_robot() -> std::net::SocketAddr {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = l.local_addr().expect("addr");
    std::thread::spawn(move || {
        let Ok((mut s, peer)) = l.accept() else {
            return;
        };
        let mut connect = [0u8; 16];
        if s.read_exact(&mut connect).is_err() {
            return;
        }
        let port = u16::from_le_bytes([connect[14], connect[15]]);
        let mut reply = Vec::new();
        for v in [0u32, 0, 15] {
            reply.extend_from_slice(&v.to_le_bytes());
        }
        reply.push(0);
        reply.extend_from_slice(&5u16.to_le_bytes());
        let _ = s.write_all(&reply);
        let u = UdpSocket::bind("127.0.0.1:0").expect("udp");
        let mut buf = [0u8; STATE_MAX_SIZE];
        let Ok(n) = RobotState::default().encode(Version::V5, &mut buf) else {
            return;
        };
        let _ = u.send_to(&buf[..n], (peer.ip(), port));
        for k in 0.. {
            let mut header = [0u8; 12];
            if s.read_exact(&mut header).is_err() {
                return;
            }
            let size = u32::from_le_bytes([header[8], header[9], header[10], header[11]]);
            let mut rest = vec![0u8; (size as usize).saturating_sub(12).min(4096)];
            if s.read_exact(&mut rest).is_err() {
                return;
            }
            let payload: &[u8] = if k == 0 { &[0, 0, 0, 0] } else { &[] };
            let mut r = header[..8].to_vec();
            r.extend_from_slice(&(12 + payload.len() as u32).to_le_bytes());
            r.extend_from_slice(payload);
            let _ = s.write_all(&r);
        }
    });
    addr
}

/// The client change franka-sim forced, checked without franka-sim: a status reply longer than
/// its 1-byte struct is accepted (libfranka only rejects shorter ones); a shorter one is not.
#[test]
fn padded_status_replies_are_accepted_like_libfranka() {
    let addr = padding_robot();
    let mut c = Client::connect(
        &addr.to_string(),
        ClientConfig {
            version: VersionChoice::V5,
            tcp_timeout: Duration::from_secs(2),
            ..ClientConfig::default()
        },
    )
    .expect("connects");
    c.set_joint_impedance([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
        .expect("a 4-byte status reply is a success");
    match c.set_cartesian_impedance([3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0]) {
        Err(ClientError::Protocol(e)) => println!("empty reply rejected: {e}"),
        other => panic!("an empty reply must be a protocol error, got {other:?}"),
    }
}
