//! Our gripper client against the emulator's gripper server over loopback.

use std::time::{Duration, Instant};

use drivers::franka::gripper_client::{Gripper, GripperError};
use drivers::franka::gripper_server::GripperServerConfig;
use drivers::franka::gripper_sim::HandConfig;
use drivers::franka::{Emulator, EmulatorConfig, EmulatorHandle};
use protocol::fci::gripper::{ConnectStatus, Request, Response};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

fn emulator(object: Option<f64>) -> EmulatorHandle {
    Emulator::start(EmulatorConfig {
        port: 0,
        gripper: Some(GripperServerConfig {
            port: 0,
            state_rate_hz: 100.0,
            hand: HandConfig {
                object_width: object,
                homing_speed: 0.2,
                ..HandConfig::default()
            },
        }),
        ..EmulatorConfig::default()
    })
    .expect("emulator")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn homing_move_grasp_and_object_removal() {
    let emu = emulator(Some(0.03));
    let addr = emu.gripper_addr.expect("gripper runs").to_string();
    let g = Gripper::connect(&addr).await.expect("connect");
    assert_eq!(g.server_version(), 3);
    assert!(g.homing().await.unwrap());
    let s = g.read_once().await.unwrap();
    assert!((s.max_width - 0.0805).abs() < 1e-9);

    // Move 0.0805 -> 0.05 at 0.1 m/s: the reply comes when the fingers arrive (~305 ms).
    let t0 = Instant::now();
    assert!(g.move_to(0.05, 0.1).await.unwrap());
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(280), "{took:?}");
    assert!((g.read_once().await.unwrap().width - 0.05).abs() < 1e-6);

    // Grasp the 30 mm object: inside the band.
    assert!(g.grasp(0.03, 0.1, 40.0, 0.005, 0.005).await.unwrap());
    let s = g.read_once().await.unwrap();
    assert!(s.is_grasped);
    assert!((s.width - 0.03).abs() < 1e-6);

    // A human takes the object: is_grasped drops.
    emu.gripper.as_ref().unwrap().set_object(None);
    tokio::time::sleep(Duration::from_millis(30)).await;
    assert!(!g.read_once().await.unwrap().is_grasped);

    // Object back; a grasp commanded at 50 mm stalls at 30 mm: outside the band.
    assert!(g.move_to(0.08, 0.2).await.unwrap());
    emu.gripper.as_ref().unwrap().set_object(Some(0.03));
    assert!(!g.grasp(0.05, 0.1, 40.0, 0.005, 0.005).await.unwrap());
    assert!(!g.read_once().await.unwrap().is_grasped);

    // Out-of-range width: Fail.
    assert!(matches!(
        g.move_to(0.2, 0.1).await,
        Err(GripperError::CommandFailed)
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_during_a_slow_grasp_aborts_it() {
    let emu = emulator(None);
    let g = Gripper::connect(&emu.gripper_addr.unwrap().to_string())
        .await
        .unwrap();
    let g2 = g.clone();
    let t0 = Instant::now();
    let grasp = tokio::spawn(async move { g2.grasp(0.0, 0.01, 40.0, 0.005, 0.005).await });
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(g.stop().await.unwrap(), "stop answers while the grasp runs");
    let r = grasp.await.unwrap();
    assert!(matches!(r, Err(GripperError::Aborted)), "{r:?}");
    assert!(
        t0.elapsed() < Duration::from_secs(2),
        "the 8 s grasp was cut short"
    );
    let s = g.read_once().await.unwrap();
    assert!(
        s.width > 0.07 && s.width < 0.08,
        "fingers stopped where they were: {}",
        s.width
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_version_is_rejected_and_bad_bytes_close_the_connection() {
    let emu = emulator(None);
    let addr = emu.gripper_addr.unwrap();
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(
        &Request::Connect {
            version: 2,
            udp_port: 9,
        }
        .to_vec(0)
        .unwrap(),
    )
    .await
    .unwrap();
    let mut buf = [0u8; 14];
    s.read_exact(&mut buf).await.unwrap();
    let (_, r) = Response::decode(&buf).unwrap();
    assert_eq!(
        r,
        Response::Connect {
            status: ConnectStatus::IncompatibleLibraryVersion,
            version: 3
        }
    );
    drop(s);
    // Garbage: the server closes, and serves the next client.
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(&[0xff; 32]).await.unwrap();
    let n = tokio::time::timeout(Duration::from_secs(6), s.read(&mut buf))
        .await
        .expect("no hang")
        .unwrap_or(0);
    assert_eq!(n, 0);
    let g = Gripper::connect(&addr.to_string()).await.unwrap();
    assert!(g.read_once().await.is_ok());
}
