//! Foxglove's reference Python reader (`mcap` 1.6.0 + `mcap-protobuf-support` 0.6.0, installed by
//! `scripts/peers/mcap/setup.sh` into `<repo>/.venv-mcap`) opens a closed-loop `bridge run`
//! capture and decodes every message of every channel with the schemas embedded in the file;
//! its per-channel counts and `monotonic_ns` sums equal ours. If the venv is missing the test
//! FAILS, unless `HRC_SKIP_INTEROP=1`, in which case it prints "skipped: ..." and returns.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use bridge::capture::pb;
use bridge::inspect::inspect_file;
use prost::Message;

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// The venv's python, or `None` after printing "skipped" (only with HRC_SKIP_INTEROP=1).
fn require_reader() -> Option<PathBuf> {
    let py = repo_root().join(".venv-mcap/bin/python");
    let why = if !py.exists() {
        format!(
            "{} is missing; run `bash scripts/peers/mcap/setup.sh`",
            py.display()
        )
    } else {
        let ok = Command::new(&py)
            .args(["-c", "import mcap, mcap_protobuf.decoder"])
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Some(py);
        }
        format!(
            "{} cannot import mcap / mcap_protobuf; re-run `bash scripts/peers/mcap/setup.sh`",
            py.display()
        )
    };
    if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
        println!("skipped: {why} (HRC_SKIP_INTEROP=1)");
        None
    } else {
        panic!("interop peer unavailable: {why}. Set HRC_SKIP_INTEROP=1 to skip.");
    }
}

/// Our own wrapping sum of `monotonic_ns` per topic, decoding with the prost types.
fn monotonic_sums(bytes: &[u8]) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let d = &m.data[..];
        let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
        let mono = match schema.unwrap_or_default() {
            "hrc.capture.v1.RawFrame" => pb::RawFrame::decode(d).unwrap().monotonic_ns,
            "hrc.capture.v1.TransportCycle" => pb::TransportCycle::decode(d).unwrap().monotonic_ns,
            "hrc.capture.v1.Signals" => pb::Signals::decode(d).unwrap().monotonic_ns,
            "hrc.capture.v1.LoopTiming" => pb::LoopTiming::decode(d).unwrap().monotonic_ns,
            "hrc.capture.v1.SafetyEvent" => pb::SafetyEvent::decode(d).unwrap().monotonic_ns,
            "hrc.capture.v1.TapStats" => pb::TapStats::decode(d).unwrap().monotonic_ns,
            _ => 0,
        };
        let s = out.entry(m.channel.topic.clone()).or_insert(0u64);
        *s = s.wrapping_add(mono);
    }
    out
}

#[test]
fn the_python_mcap_reader_decodes_every_channel() {
    let Some(py) = require_reader() else { return };
    let dir = std::env::temp_dir().join(format!("bridge-capture-python-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    common::closed_loop_capture(&path, "capture_python.toml");

    let out = Command::new(&py)
        .arg(repo_root().join("scripts/peers/mcap/read_capture.py"))
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "read_capture.py failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["errors"], serde_json::json!([]));
    let py_channels = report["channels"].as_object().unwrap();

    let ours = inspect_file(&path).unwrap();
    let sums = monotonic_sums(&std::fs::read(&path).unwrap());
    assert!(
        ours.channels.len() >= 12,
        "{} channels",
        ours.channels.len()
    );
    assert_eq!(py_channels.len(), ours.channels.len(), "same channel set");
    for c in &ours.channels {
        let p = &py_channels
            .get(&c.topic)
            .unwrap_or_else(|| panic!("python did not see {}", c.topic));
        assert_eq!(p["schema"], c.schema.as_str(), "{}", c.topic);
        assert_eq!(p["message_encoding"], "protobuf");
        assert_eq!(p["messages"], c.messages, "{} messages", c.topic);
        assert_eq!(p["decoded"], c.messages, "{} all decoded", c.topic);
        assert_eq!(report["summary_counts"][&c.topic], c.messages);
        assert_eq!(p["monotonic_ns_sum"], sums[&c.topic], "{} values", c.topic);
    }
    for topic in [
        "/raw/netft/rx",
        "/raw/sawyer/tx",
        "/transport/cycle",
        "/sawyer/right_hand_pose",
        "/tf",
    ] {
        assert!(py_channels.contains_key(topic), "{topic}");
    }
    assert!(sums["/transport/cycle"] > 0);
    let _ = std::fs::remove_dir_all(&dir);
}
