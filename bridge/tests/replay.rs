//! `bridge replay`: a closed-loop transport run against in-process emulators replays bit for
//! bit; the same capture with one recorded output altered is reported as a mismatch (exit 1);
//! a file that is not a capture exits 2.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use bridge::capture::{Capture, CaptureOptions, foxglove, pb};
use bridge::experiment::replay::{replay_bytes, replay_file};
use bridge::safety::StopReason;
use prost::Message as _;

/// Rewrites `src` into `dst` through the capture writer, letting `edit` change each cycle.
fn rewrite(src: &[u8], dst: &Path, mut edit: impl FnMut(&mut pb::TransportCycle)) {
    let mut info = None;
    let mut rest = Vec::new();
    for m in mcap::MessageStream::new(src).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/run_info" {
            info = Some(pb::RunInfo::decode(&m.data[..]).unwrap());
        } else {
            rest.push((m.channel.topic.clone(), m.log_time, m.data.into_owned()));
        }
    }
    let mut cap = Capture::create(dst, &CaptureOptions::default(), &info.unwrap()).unwrap();
    for (topic, t, data) in rest {
        match topic.as_str() {
            "/transport/cycle" => {
                let mut c = pb::TransportCycle::decode(&data[..]).unwrap();
                edit(&mut c);
                let ch = cap.channel::<pb::TransportCycle>(&topic).unwrap();
                cap.write(ch, t, &c).unwrap();
            }
            "/transport/signals" => {
                let ch = cap.channel::<pb::Signals>(&topic).unwrap();
                cap.write(ch, t, &pb::Signals::decode(&data[..]).unwrap())
                    .unwrap();
            }
            "/timing" => {
                let ch = cap.channel::<pb::LoopTiming>(&topic).unwrap();
                cap.write(ch, t, &pb::LoopTiming::decode(&data[..]).unwrap())
                    .unwrap();
            }
            "/safety" => {
                cap.safety_event(&pb::SafetyEvent::decode(&data[..]).unwrap())
                    .unwrap();
            }
            "/raw/taps" => {
                let ch = cap.channel::<pb::TapStats>(&topic).unwrap();
                cap.write(ch, t, &pb::TapStats::decode(&data[..]).unwrap())
                    .unwrap();
            }
            "/sawyer/right_hand_pose" => {
                let ch = cap.channel::<foxglove::PoseInFrame>(&topic).unwrap();
                cap.write(ch, t, &foxglove::PoseInFrame::decode(&data[..]).unwrap())
                    .unwrap();
            }
            "/tf" => {
                let ch = cap.channel::<foxglove::FrameTransform>(&topic).unwrap();
                cap.write(ch, t, &foxglove::FrameTransform::decode(&data[..]).unwrap())
                    .unwrap();
            }
            raw if raw.starts_with("/raw/") => {
                cap.raw_frame(&pb::RawFrame::decode(&data[..]).unwrap())
                    .unwrap();
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    cap.finish().unwrap();
}

fn bridge_exit(args: &[&str], file: &Path) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .arg(file)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn a_closed_loop_capture_replays_bit_for_bit_and_an_altered_output_is_caught() {
    let dir: PathBuf = std::env::temp_dir().join(format!("bridge-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let original = dir.join("run.mcap");
    let run = common::closed_loop_capture(&original, "replay.toml");
    assert_eq!(run.ring_drops, 0);
    assert_eq!(run.stop_reason, Some(StopReason::EndOfRun), "planned end");
    assert!(run.cycles > 60, "about 75 cycles in 1.5 s: {}", run.cycles);

    let report = replay_file(&original).unwrap();
    println!("{}", report.summary_text());
    assert_eq!(report.cycles, run.cycles);
    assert_eq!(report.missing_cycles, 0);
    // The controller runs every cycle until the end-of-run ramp.
    assert!(report.compared + 15 >= run.cycles && report.compared < run.cycles);
    assert_eq!(report.signal_cycles, report.compared);
    // 14 controller outputs, 7 sent values (all these cycles are `running`), 36 signals.
    assert_eq!(report.values_compared, report.compared * 57);
    assert_eq!(report.first_mismatch, None, "{}", report.summary_text());
    assert_eq!(report.exit_code(), 0);

    // The capture moved: the push made the controller command a nonzero velocity.
    let bytes = std::fs::read(&original).unwrap();
    let mut peak = 0.0f64;
    let mut ran = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/transport/cycle" {
            let c = pb::TransportCycle::decode(&m.data[..]).unwrap();
            if c.controller_ran {
                peak = c.dq_command.iter().fold(peak, |a, x| a.max(x.abs()));
                ran.push(c.cycle);
            }
        }
    }
    println!("peak |q̇_c| {peak} rad/s");
    assert!(peak > 1e-3, "the push should move the command: peak {peak}");

    // Alter one recorded q̇_c entry by one ulp in a cycle in the middle.
    let target = ran[ran.len() / 2];
    let altered = dir.join("altered.mcap");
    let mut original_value = None;
    rewrite(&bytes, &altered, |c| {
        if c.cycle == target {
            let v = c.dq_command[3];
            original_value = Some(v);
            c.dq_command[3] = f64::from_bits(v.to_bits() ^ 1);
        }
    });
    let original_value = original_value.unwrap();
    let bad = replay_bytes(&std::fs::read(&altered).unwrap()).unwrap();
    println!("{}", bad.summary_text());
    let m = bad.first_mismatch.clone().expect("mismatch reported");
    assert_eq!(m.cycle, target);
    assert_eq!(m.field, "dq_command[3]");
    assert_eq!(m.replayed.to_bits(), original_value.to_bits());
    assert_eq!(m.recorded.to_bits(), original_value.to_bits() ^ 1);
    // Only that cycle differs: the replayed controller never reads recorded outputs.
    assert_eq!(bad.mismatched_cycles, 1);
    assert_eq!(bad.compared, report.compared);
    assert_eq!(bad.exit_code(), 1);

    // Altering only the ramped command actually sent is not a controller mismatch.
    let ramp_edited = dir.join("ramp.mcap");
    rewrite(&bytes, &ramp_edited, |c| {
        if !c.controller_ran && !c.sent_command.is_empty() {
            c.sent_command[0] += 1.0;
        }
    });
    assert_eq!(replay_file(&ramp_edited).unwrap().first_mismatch, None);
    // While running, what was sent must be the controller's output itself.
    let sent_edited = dir.join("sent.mcap");
    rewrite(&bytes, &sent_edited, |c| {
        if c.cycle == target {
            c.sent_command[6] += 1e-9;
        }
    });
    let m = replay_file(&sent_edited).unwrap().first_mismatch.unwrap();
    assert_eq!((m.cycle, m.field.as_str()), (target, "sent_command[6]"));

    // The command line: exit codes 0, 1 and 2.
    let (code, out) = bridge_exit(&["replay"], &original);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("all match"), "{out}");
    let (code, out) = bridge_exit(&["replay"], &altered);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains(&format!("first at cycle {target}, dq_command[3]")),
        "{out}"
    );
    let (code, out) = bridge_exit(&["replay", "--json"], &altered);
    assert_eq!(code, 1);
    let json: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(json["first_mismatch"]["cycle"], target);
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    assert_eq!(bridge_exit(&["replay"], &junk).0, 2);
    assert_eq!(bridge_exit(&["replay"], &dir.join("absent.mcap")).0, 2);
    let _ = std::fs::remove_dir_all(&dir);
}
