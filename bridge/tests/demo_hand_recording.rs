//! A recording drives the handover world, as a user runs it: `bridge emulate mtw
//! --write-mtb` (two MTws), `bridge import`, then `bridge demo handover --clock virtual
//! --hand-recording REC.mcap --hand-mtw ID`. The world's true hand (its ground-truth CSV)
//! follows the chosen MTw's recorded orientation relative to its first sample and holds the
//! last sample after the end; the controller's MTw angles end on it; the report names the
//! recording. Damaged, empty or foreign files and an unknown MTw are typed errors with exit 2.

#[path = "common/out_dir.rs"]
mod out_dir;

use std::path::Path;
use std::process::{Command, Output, Stdio};

use bridge::capture::{Capture, CaptureOptions, pb};
use bridge::hand_recording::{HandRecording, HandRecordingError};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use out_dir::OutDir;
use prost::Message as _;

const RATE_HZ: f64 = 100.0;
const RECORDED_S: &str = "10";
const MTW: &str = "00B41001";

fn bridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("running bridge")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `bridge emulate mtw --mtws 2 … --write-mtb`, then `bridge import`: the capture.
fn recording(dir: &Path) -> std::path::PathBuf {
    let mtb = dir.join("hands.mtb");
    let mcap = dir.join("hands.mcap");
    let o = bridge(&[
        "emulate",
        "mtw",
        "--mtws",
        "2",
        "--seconds",
        RECORDED_S,
        "--rate",
        "100",
        "--write-mtb",
        s(&mtb),
    ]);
    assert!(o.status.success(), "emulate: {}", stderr(&o));
    let o = bridge(&["import", s(&mtb), "--out", s(&mcap), "--no-progress"]);
    assert!(o.status.success(), "import: {}", stderr(&o));
    mcap
}

/// The MTw's recorded orientation read straight from the capture: (time since the first
/// sample from the frame numbers, quaternion).
fn recorded(mcap: &Path, id: &str) -> Vec<(f64, UnitQuaternion<f64>)> {
    let bytes = std::fs::read(mcap).unwrap();
    let topic = format!("/xsens/mtw/{id}/orientation");
    let mut out = Vec::new();
    let mut frame0 = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != topic {
            continue;
        }
        let o = pb::MtwOrientation::decode(&m.data[..]).unwrap();
        let f0 = *frame0.get_or_insert(o.frame);
        let q = &o.quaternion;
        out.push((
            (o.frame - f0) as f64 / RATE_HZ,
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
        ));
    }
    out
}

fn rot_zyx(a: f64, b: f64, g: f64) -> Matrix3<f64> {
    (Rotation3::from_axis_angle(&Vector3::z_axis(), g)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), a))
    .into_inner()
}

/// Rotation angle between two rotations, precise near zero.
fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let d = a.transpose() * b;
    let s = 0.5
        * Vector3::new(
            d[(2, 1)] - d[(1, 2)],
            d[(0, 2)] - d[(2, 0)],
            d[(1, 0)] - d[(0, 1)],
        )
        .norm();
    s.atan2((d.trace() - 1.0) / 2.0)
}

/// The recording's R(t₀)ᵀ R(t₀ + τ), on the arc between samples, the last one after the end.
fn recorded_relative(rec: &[(f64, UnitQuaternion<f64>)], tau: f64) -> Matrix3<f64> {
    let q0 = rec[0].1.inverse();
    let rel = |k: usize| q0 * rec[k].1;
    let last = rec.len() - 1;
    let q = if tau >= rec[last].0 {
        rel(last)
    } else {
        let k = rec.partition_point(|(t, _)| *t <= tau) - 1;
        let s = (tau - rec[k].0) / (rec[k + 1].0 - rec[k].0);
        rel(k).slerp(&rel(k + 1), s)
    };
    q.to_rotation_matrix().into_inner()
}

#[test]
fn the_world_hand_replays_the_recorded_mtw_and_the_report_says_so() {
    let dir = OutDir::new("bridge-demo-hand-recording");
    let mcap = recording(dir.path());
    let rec = recorded(&mcap, MTW);
    assert!(rec.len() > 900, "{} samples", rec.len());
    let duration = rec.last().unwrap().0;
    let out = dir.path().join("demo");
    let o = bridge(&[
        "demo",
        "handover",
        "--clock",
        "virtual",
        "--hand-recording",
        s(&mcap),
        "--hand-mtw",
        MTW,
        "--seconds",
        "12",
        "--out",
        s(&out),
        "--json",
    ]);
    let err = stderr(&o);
    // It ran (0: every outcome met, 1: some missed; the recording's turns are not the script's).
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "{:?}\n{err}",
        o.status
    );
    assert!(
        err.contains(&format!("MTw {MTW} (--hand-mtw)")),
        "says which MTw: {err}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    println!("{stdout}");
    let json_at = stdout.find("\n{\n").expect("the JSON report");
    let report: serde_json::Value = serde_json::from_str(&stdout[json_at..]).unwrap();
    let h = &report["hand_recording"];
    assert_eq!(h["mtw_id"], MTW);
    assert_eq!(h["chosen"], "asked");
    assert_eq!(h["available"], serde_json::json!(["00B41000", MTW]));
    assert_eq!(h["samples"].as_u64(), Some(rec.len() as u64));
    assert!((h["duration_s"].as_f64().unwrap() - duration).abs() < 1e-9);
    let held = h["held_last_s"].as_f64().unwrap();
    assert!(held > 1.0, "the run outlasts the recording: {h}");
    assert!(stdout.contains(&format!("hand: recording {}, MTw {MTW}", mcap.display())));

    // The world's true hand vs the recording, at every ground-truth sample of the script.
    // Bound (ours): the CSV prints the angles to 1e-6 rad (≤ 1.5e-6 rad of rotation) and the
    // script time to 1 ms, which the 1 kHz world step hits exactly; the replay turns on the
    // same arc as a slerp: 1e-5 rad.
    const BOUND_RAD: f64 = 1e-5;
    let csv = std::fs::read_to_string(out.join("handover-world.csv")).unwrap();
    let (mut rows, mut moving, mut after_end) = (0, 0, 0);
    let mut worst = 0.0f64;
    for line in csv.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let tau: f64 = c[1].parse().unwrap();
        if tau <= 0.0 {
            continue;
        }
        let e: Vec<f64> = (9..12).map(|i| c[i].parse().unwrap()).collect();
        let world = rot_zyx(e[0], e[1], e[2]);
        let want = recorded_relative(&rec, tau);
        worst = worst.max(angle(&world, &want));
        rows += 1;
        if angle(&want, &Matrix3::identity()) > 10f64.to_radians() {
            moving += 1;
        }
        if tau > duration {
            after_end += 1;
        }
    }
    println!(
        "{rows} world samples ({moving} turned > 10°, {after_end} after the recording): \
         worst {worst:.2e} rad"
    );
    assert!(rows > 1000 && moving > 100 && after_end > 100);
    assert!(worst < BOUND_RAD, "{worst} rad");

    // The controller met it: its MTw angles at the end, the hand at rest on the last sample
    // for > 1 s, are the recording's last relative orientation. Bound (ours, from neither the
    // paper nor the device): the demo's 2.5° allowance for the MTw estimate's error against the
    // truth (TRUE_ORIENTATION_ALLOWANCE_DEG), itself taken from measured runs; issue 14 item 3
    // replaces it with a bound from an MTw error model. Measured 1.7° after 62° of turns.
    let bytes = std::fs::read(out.join("handover.mcap")).unwrap();
    let last = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/handover/cycle")
        .last()
        .map(|m| pb::HandoverCycle::decode(&m.data[..]).unwrap())
        .unwrap();
    let e = &last.imu_euler;
    let sensed = rot_zyx(e[0], e[1], e[2]);
    let end = recorded_relative(&rec, duration);
    let chain = angle(&sensed, &end).to_degrees();
    println!(
        "controller's MTw angles at the end vs the recording: {chain:.3}° (recording turned {:.1}°)",
        angle(&end, &Matrix3::identity()).to_degrees()
    );
    assert!(
        chain < bridge::experiment::handover::demo::TRUE_ORIENTATION_ALLOWANCE_DEG,
        "{chain}°"
    );
}

/// An MCAP capture with the project's writer: `orientations` on MTw 00B41000's channel.
fn capture_with(path: &Path, orientations: &[pb::MtwOrientation]) {
    let mut cap = Capture::create(path, &CaptureOptions::default(), &pb::RunInfo::default())
        .expect("capture");
    if !orientations.is_empty() {
        let ch = cap
            .channel::<pb::MtwOrientation>("/xsens/mtw/00B41000/orientation")
            .unwrap();
        for (i, o) in orientations.iter().enumerate() {
            cap.write(ch, i as u64 * 10_000_000, o).unwrap();
        }
    }
    cap.finish().unwrap();
}

fn orientation(frame: i64, q: &[f64]) -> pb::MtwOrientation {
    pb::MtwOrientation {
        device_id: 0x00B4_1000,
        frame,
        quaternion: q.to_vec(),
        ..pb::MtwOrientation::default()
    }
}

#[test]
fn damaged_empty_or_foreign_files_and_an_unknown_mtw_are_typed_errors_with_exit_2() {
    let dir = OutDir::new("bridge-hand-recording-errors");
    let d = dir.path();
    let mcap = recording(d);
    let load = |p: &Path, mtw: Option<&str>| HandRecording::load(p, mtw);

    // The good one: two MTws, the lowest taken without --hand-mtw.
    let r = load(&mcap, None).unwrap();
    assert_eq!(r.mtw_id, 0x00B4_1000);
    assert!(
        r.describe().contains("the first of 2 MTws"),
        "{}",
        r.describe()
    );

    let garbage = d.join("garbage.mcap");
    std::fs::write(&garbage, b"\x89MCAX not really").unwrap();
    let empty_file = d.join("empty.mcap");
    std::fs::write(&empty_file, b"").unwrap();
    let cut = d.join("cut.mcap");
    let whole = std::fs::read(&mcap).unwrap();
    std::fs::write(&cut, &whole[..whole.len() / 2]).unwrap();
    let no_channel = d.join("no-orientation.mcap");
    capture_with(&no_channel, &[]);
    let nan = d.join("nan.mcap");
    capture_with(
        &nan,
        &[
            orientation(0, &[1.0, 0.0, 0.0, 0.0]),
            orientation(1, &[f64::NAN, 0.0, 0.0, 0.0]),
        ],
    );
    let short = d.join("three-components.mcap");
    capture_with(&short, &[orientation(0, &[1.0, 0.0, 0.0])]);

    assert!(matches!(
        load(&garbage, None),
        Err(HandRecordingError::NotMcap { .. })
    ));
    assert!(matches!(
        load(&empty_file, None),
        Err(HandRecordingError::NotMcap { .. })
    ));
    assert!(matches!(
        load(&d.join("absent.mcap"), None),
        Err(HandRecordingError::Read { .. })
    ));
    assert!(
        matches!(load(&cut, None), Err(HandRecordingError::Malformed { .. })),
        "{:?}",
        load(&cut, None).map(|r| r.describe())
    );
    assert!(matches!(
        load(&no_channel, None),
        Err(HandRecordingError::NoOrientation { .. })
    ));
    assert!(matches!(
        load(&nan, None),
        Err(HandRecordingError::Sample { .. })
    ));
    assert!(matches!(
        load(&short, None),
        Err(HandRecordingError::Decode { index: 0, .. })
    ));
    assert!(matches!(
        load(&mcap, Some("00B4FFFF")),
        Err(HandRecordingError::UnknownMtw {
            wanted: 0x00B4_FFFF,
            ..
        })
    ));
    assert!(matches!(
        load(&mcap, Some("left hand")),
        Err(HandRecordingError::BadMtwId(_))
    ));

    // The command: exit 2, one clear line, before anything runs.
    let demo = |file: &Path, extra: &[&str]| {
        let out = d.join("demo-not-run");
        let mut args = vec![
            "demo",
            "handover",
            "--clock",
            "virtual",
            "--out",
            s(&out),
            "--hand-recording",
            s(file),
        ];
        args.extend_from_slice(extra);
        let o = bridge(&args);
        assert!(!out.exists(), "nothing ran");
        o
    };
    for (file, extra, says) in [
        (&garbage, &[][..], "not an MCAP file"),
        (&cut, &[][..], "malformed MCAP"),
        (&no_channel, &[][..], "no MTw orientation channel"),
        (&nan, &[][..], "not a finite unit quaternion"),
        (
            &mcap,
            &["--hand-mtw", "00B4FFFF"][..],
            "no MTw 00B4FFFF; it has 00B41000, 00B41001",
        ),
    ] {
        let o = demo(file, extra);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{file:?}: {err}");
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].contains(says), "{file:?}: {err}");
    }
}
