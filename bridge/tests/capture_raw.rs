//! Raw wire frames in a `bridge run` capture: after a closed-loop transport run against the
//! emulators, `/raw/<device>/<rx|tx>` hold every Net F/T and Sawyer datagram, their counts are
//! consistent with the decoded channels and the drop counts, and the frames decode with the
//! protocol codecs to exactly the values the cycle records carry. The Foxglove pose channels
//! carry the forward kinematics of the recorded joints.

mod common;
#[path = "common/topics.rs"]
mod topics;

use std::time::Duration;

use bridge::capture::{foxglove, pb};
use drivers::netft::driver::read_calinfo_tcp;
use drivers::netft::{NetFtEmulator, NetFtEmulatorConfig, SharedWrench};
use protocol::netft::Calibration;
use protocol::netft::rdt::{self, RdtCommand, RdtRequest};
use protocol::sawyer::{self, JointCommand, datagram::Body};
use topics::{decoded, messages};

/// The calibration the emulator's defaults give (the run read it over TCP, which is not tapped).
fn default_calibration() -> Calibration {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let emu = NetFtEmulator::start(
            NetFtEmulatorConfig::default(),
            Box::new(SharedWrench::new([0.0; 6])),
        )
        .await
        .unwrap();
        let info = read_calinfo_tcp(emu.tcp_addr(), Duration::from_secs(1))
            .await
            .unwrap();
        Calibration::from_calinfo(&info).unwrap()
    })
}

#[test]
fn raw_frames_are_recorded_and_decode_to_the_cycle_values() {
    let dir = std::env::temp_dir().join(format!("bridge-capture-raw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let run = common::closed_loop_capture(&path, "capture_raw.toml");
    println!("{}", run.summary_text());
    let all = messages(&std::fs::read(&path).unwrap());

    let cycles: Vec<pb::TransportCycle> = decoded(&all, "/transport/cycle");
    let netft_rx: Vec<pb::RawFrame> = decoded(&all, "/raw/netft/rx");
    let netft_tx: Vec<pb::RawFrame> = decoded(&all, "/raw/netft/tx");
    let sawyer_rx: Vec<pb::RawFrame> = decoded(&all, "/raw/sawyer/rx");
    let sawyer_tx: Vec<pb::RawFrame> = decoded(&all, "/raw/sawyer/tx");
    assert_eq!(cycles.len() as u64, run.cycles);

    // Metadata of every frame.
    for (frames, device, dir) in [
        (&netft_rx, "netft", pb::Direction::Rx),
        (&netft_tx, "netft", pb::Direction::Tx),
        (&sawyer_rx, "sawyer", pb::Direction::Rx),
        (&sawyer_tx, "sawyer", pb::Direction::Tx),
    ] {
        for f in frames.iter() {
            assert_eq!((f.device.as_str(), f.direction()), (device, dir));
            assert_eq!(f.transport, "udp");
            assert!(f.peer.starts_with("127.0.0.1:"), "peer {}", f.peer);
            assert!(f.monotonic_ns > 0 && f.wall_time.is_some());
        }
        let mono: Vec<u64> = frames.iter().map(|f| f.monotonic_ns).collect();
        assert!(mono.windows(2).all(|w| w[0] <= w[1]), "{device} in order");
    }

    // Drop counts: reported in the run summary and in /raw/taps, zero on an idle machine, and
    // the recorded counts match the summary.
    let taps: Vec<pb::TapStats> = decoded(&all, "/raw/taps");
    for t in &run.taps {
        let last = taps.iter().rev().find(|s| s.device == t.device).unwrap();
        assert_eq!(
            (last.rx_frames, last.tx_frames, last.dropped),
            (t.rx_frames, t.tx_frames, t.dropped)
        );
        assert_eq!(t.dropped, 0, "{} dropped frames", t.device);
        let (rx, tx) = match t.device.as_str() {
            "netft" => (&netft_rx, &netft_tx),
            "sawyer" => (&sawyer_rx, &sawyer_tx),
            other => panic!("unexpected tap {other}"),
        };
        assert_eq!(
            (rx.len() as u64, tx.len() as u64),
            (t.rx_frames, t.tx_frames)
        );
    }
    assert_eq!(run.taps.len(), 2);
    // ... and by `bridge inspect`, and in the run summary.
    let inspected = bridge::inspect::inspect_file(&path).unwrap();
    assert_eq!(inspected.taps.len(), 2);
    for (seen, t) in inspected.taps.iter().zip(&run.taps) {
        assert_eq!(
            (
                seen.device.as_str(),
                seen.rx_frames,
                seen.tx_frames,
                seen.dropped
            ),
            (t.device.as_str(), t.rx_frames, t.tx_frames, t.dropped)
        );
    }
    assert!(inspected.text().contains("wire taps"));
    assert!(run.summary_text().contains("raw netft: rx"));

    // Net F/T: the start request went out first; every RDT record the loop used is in a raw
    // datagram, and decoding those counts with the calibration gives the cycle's wrench exactly.
    let first = RdtRequest::decode(&netft_tx[0].data).unwrap();
    assert_eq!(first.command, RdtCommand::StartRealtime);
    let distinct_netft_samples = {
        let mut s: Vec<u64> = cycles.iter().map(|c| c.netft_seq).collect();
        s.dedup();
        s.len()
    };
    let records: Vec<rdt::RdtRecord> = netft_rx
        .iter()
        .flat_map(|f| rdt::decode_datagram(&f.data).unwrap().collect::<Vec<_>>())
        .collect();
    assert!(
        records.len() >= distinct_netft_samples,
        "{} raw records < {} distinct samples used",
        records.len(),
        distinct_netft_samples
    );
    let cal = default_calibration();
    let wrench_of = |r: &rdt::RdtRecord| cal.wrench(&r.counts).to_array();
    let raw_wrenches: Vec<[f64; 6]> = records.iter().map(wrench_of).collect();
    let pushed: Vec<&pb::TransportCycle> = cycles
        .iter()
        .filter(|c| c.wrench.iter().any(|x| x.abs() > 0.1))
        .collect();
    assert!(!pushed.is_empty(), "the push shows in the cycle wrenches");
    for c in pushed
        .iter()
        .copied()
        .take(5)
        .chain(cycles.iter().step_by(10))
    {
        assert!(
            raw_wrenches.iter().any(|w| w[..] == c.wrench[..]),
            "cycle {} wrench {:?} is in no raw record",
            c.cycle,
            c.wrench
        );
    }

    // Sawyer: the joint state each cycle used is a raw JointState; every command sent is a raw
    // JointCommand with exactly those velocities.
    let states: Vec<[f64; 7]> = sawyer_rx
        .iter()
        .filter_map(|f| match sawyer::decode_datagram(&f.data).unwrap().body {
            Some(Body::JointState(js)) => JointCommand::ordered(&js.names, &js.position),
            _ => None,
        })
        .collect();
    let commands: Vec<Vec<f64>> = sawyer_tx
        .iter()
        .filter_map(|f| match sawyer::decode_datagram(&f.data).unwrap().body {
            Some(Body::JointCommand(jc)) => Some(jc.velocity),
            _ => None,
        })
        .collect();
    let distinct_states = {
        let mut s: Vec<u64> = cycles.iter().map(|c| c.robot_seq).collect();
        s.dedup();
        s.len()
    };
    assert!(states.len() >= distinct_states);
    for c in cycles.iter().step_by(7) {
        assert!(
            states.iter().any(|q| q[..] == c.q[..]),
            "cycle {} q is in no raw JointState",
            c.cycle
        );
    }
    let sent: Vec<&pb::TransportCycle> = cycles
        .iter()
        .filter(|c| !c.sent_command.is_empty())
        .collect();
    assert!(sent.len() > 10);
    assert!(
        commands.len() >= sent.len() - 1,
        "every command is on the wire"
    );
    for c in &sent {
        assert!(
            commands.contains(&c.sent_command),
            "cycle {} command not on the wire",
            c.cycle
        );
    }

    // Foxglove: one pose and one transform per cycle with a joint state, from the cycle's q.
    let poses: Vec<foxglove::PoseInFrame> = decoded(&all, "/sawyer/right_hand_pose");
    let tfs: Vec<foxglove::FrameTransform> = decoded(&all, "/tf");
    assert_eq!(poses.len(), cycles.len());
    assert_eq!(tfs.len(), cycles.len());
    let c = &cycles[cycles.len() / 2];
    let q: [f64; 7] = c.q.clone().try_into().unwrap();
    let x = controllers::model::sawyer::forward_kinematics(&controllers::model::Joints::from(q));
    let p = poses[cycles.len() / 2].pose.unwrap();
    let pos = p.position.unwrap();
    assert_eq!(
        [pos.x, pos.y, pos.z],
        [x.translation.x, x.translation.y, x.translation.z]
    );
    let o = p.orientation.unwrap();
    assert!(((o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w) - 1.0).abs() < 1e-9);
    assert_eq!(poses[0].frame_id, "base");
    assert_eq!(
        (
            tfs[0].parent_frame_id.as_str(),
            tfs[0].child_frame_id.as_str()
        ),
        ("base", "right_hand")
    );
    let _ = std::fs::remove_dir_all(&dir);
}
