//! Recordings as input, as a user runs them: `bridge emulate mtw|mti --write-mtb`, `bridge
//! read --file`, `bridge import` (MCAP with raw frames, MTData2, per-MTw IMU and orientation,
//! summary), hostile files; and `bridge read mti --output` against `bridge emulate mti
//! --product mti-300`, and a missing port with its start timeout (exit code 3).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use bridge::capture::pb;
use prost::Message;

struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.0.id()) {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(pid, libc::SIGINT) };
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// Runs `bridge` to completion, failing the test after 120 s.
fn run(args: &[&str]) -> Output {
    let child = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn bridge");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(Duration::from_secs(120)) {
        Ok(out) => out.expect("bridge output"),
        Err(_) => {
            if let Ok(p) = i32::try_from(pid) {
                // SAFETY: killing our own hung child.
                unsafe { libc::kill(p, libc::SIGKILL) };
            }
            panic!("bridge {args:?} did not finish within 120 s");
        }
    }
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what}: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn topics(mcap: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let bytes = std::fs::read(mcap).expect("capture");
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("message");
        out.entry(m.channel.topic.clone())
            .or_default()
            .push(m.data.to_vec());
    }
    out
}

/// The done-when: an Awinda `.mtb` from the project's station emulator (with losses,
/// retransmissions and log blocks) becomes an MCAP with per-MTw orientation.
#[test]
fn awinda_recording_imports_to_mcap_with_per_mtw_orientation() {
    let dir = tmp_dir("import-awinda");
    let mtb = dir.join("session.mtb");
    let out = run(&[
        "emulate",
        "mtw",
        "--mtws",
        "3",
        "--loss",
        "0.1",
        "--seconds",
        "6",
        "--rate",
        "100",
        "--write-mtb",
        s(&mtb),
    ]);
    ok(&out, "emulate mtw --write-mtb");
    let mcap = dir.join("session.mcap");
    let out = run(&["import", s(&mtb), "--out", s(&mcap), "--no-progress"]);
    ok(&out, "import");
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    assert!(text.contains("6 log blocks"), "{text}");
    let t = topics(&mcap);
    for id in ["00B41000", "00B41001", "00B41002"] {
        let o = &t[&format!("/xsens/mtw/{id}/orientation")];
        assert!(o.len() > 550, "{id}: {} orientations", o.len());
        let last = pb::MtwOrientation::decode(&o[o.len() - 1][..]).unwrap();
        let n: f64 = last.quaternion.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-6, "unit quaternion");
        assert!(t[&format!("/xsens/mtw/{id}/imu")].len() > 550);
    }
    let summary = pb::XsensImportSummary::decode(&t["/xsens/import_summary"][0][..]).unwrap();
    assert_eq!(summary.update_rate_hz, 100);
    assert_eq!(summary.log_blocks, 6);
    assert_eq!(summary.bad_checksums + summary.skipped_bytes, 0);
    assert_eq!(summary.mtws.len(), 3);
    for m in &summary.mtws {
        assert!(m.retransmissions > 20, "{m:?}");
        assert_eq!(m.recovered, m.retransmissions, "{m:?}");
    }
    // Every frame of the recording is on the raw channel, bit for bit.
    let raw = &t["/raw/xsens/rx"];
    assert_eq!(raw.len() as u64, summary.frames);
    let bytes: Vec<u8> = raw
        .iter()
        .flat_map(|r| pb::RawFrame::decode(&r[..]).unwrap().data)
        .collect();
    assert_eq!(bytes, std::fs::read(&mtb).unwrap());
    assert!(t["/xsens/mtdata2"].len() > 1600);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn read_file_streams_json_lines_and_counts_hostile_bytes() {
    let dir = tmp_dir("read-file");
    let mtb = dir.join("mti.mtb");
    let out = run(&[
        "emulate",
        "mti",
        "--product",
        "mti-300",
        "--packets",
        "2500",
        "--output",
        "acc@2000,gyr@2000,quat@400",
        "--write-mtb",
        s(&mtb),
    ]);
    ok(&out, "emulate mti --write-mtb");
    let out = run(&["read", "--file", s(&mtb)]);
    ok(&out, "read --file");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    // 3 configuration replies, 2500 packets, 2 log blocks.
    assert_eq!(lines.len(), 2505);
    let blocks = lines.iter().filter(|l| l["message_id"] == "0x98").count();
    assert_eq!(blocks, 2);
    let quats = lines
        .iter()
        .filter(|l| {
            l["payload"]["MtData2"]["items"]
                .as_array()
                .is_some_and(|i| i.iter().any(|x| x["name"] == "Quaternion"))
        })
        .count();
    assert_eq!(quats, 500);
    // Hostile: garbage in front, a cut at the end. Counted, exit 0, never a panic.
    let mut bytes = vec![0x00, 0xFA, 0xFF, 0x36, 0xFF, 0x07, 0xD0, 0x11];
    let good = std::fs::read(&mtb).unwrap();
    bytes.extend(&good[..good.len() - 7]);
    let bad = dir.join("bad.mtb");
    std::fs::write(&bad, &bytes).unwrap();
    let out = run(&["read", "--file", s(&bad)]);
    ok(&out, "read --file (hostile)");
    let n = String::from_utf8_lossy(&out.stdout).lines().count();
    assert_eq!(n, 2504, "the cut last packet is lost, nothing else");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut at the end 1"), "{err}");
    // A file that does not exist: a clear error, exit 2.
    let out = run(&["read", "--file", "/nonexistent/rec.mtb"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/rec.mtb"));
    let _ = std::fs::remove_dir_all(&dir);
}

fn wait_for(path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !path.exists() {
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The done-when on the wire: `bridge emulate mti --product mti-300` accepts 2000 Hz
/// acceleration and rate of turn with 400 Hz orientation and streams it to `bridge read`.
#[test]
fn read_mti_output_at_2000_hz_from_the_emulated_mti_300() {
    let dir = tmp_dir("read-mti-2000");
    let link = dir.join("mti");
    let _emu = ChildGuard(
        Command::new(env!("CARGO_BIN_EXE_bridge"))
            .args(["emulate", "mti", "--product", "mti-300", "--link", s(&link)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn emulator"),
    );
    wait_for(&link);
    let out = run(&[
        "read",
        "mti",
        "--port",
        s(&link),
        "--output",
        "acc@2000,gyr@2000,quat@400",
        "--count",
        "4000",
    ]);
    ok(&out, "read mti --output");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    assert_eq!(lines.len(), 4000);
    let mut quats = 0;
    for l in &lines {
        let items = l["items"].as_array().expect("items with --output");
        let names: Vec<&str> = items.iter().filter_map(|i| i["name"].as_str()).collect();
        assert!(
            names.contains(&"Acceleration") && names.contains(&"RateOfTurn"),
            "{names:?}"
        );
        quats += usize::from(names.contains(&"Quaternion"));
    }
    assert!(
        (790..=810).contains(&quats),
        "{quats} quaternions in 4000 packets"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    println!("{err}");
    let stats_line = err
        .lines()
        .find(|l| l.starts_with("stats: "))
        .expect("stats");
    let stats: serde_json::Value = serde_json::from_str(&stats_line[7..]).unwrap();
    println!("received rate {} Hz", stats["rate_hz"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn missing_port_one_message_and_exit_code_3() {
    let port = "/dev/ttyUSB-bridge-test-missing";
    let started = Instant::now();
    let out = run(&["read", "mti", "--port", port, "--start-timeout", "1.5"]);
    let elapsed = started.elapsed();
    assert_eq!(out.status.code(), Some(3), "{out:?}");
    assert!(elapsed < Duration::from_secs(10), "{elapsed:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    let explained = err
        .lines()
        .filter(|l| l.contains(&format!("serial port {port} does not exist. Check")))
        .count();
    // Once in the log and once in the final error.
    assert_eq!(explained, 2, "{err}");
    assert!(err.contains("gave up after the start timeout"), "{err}");
}
