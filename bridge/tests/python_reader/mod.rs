//! Foxglove's reference Python reader (`mcap` 1.6.0 + `mcap-protobuf-support` 0.6.0, installed by
//! `scripts/peers/mcap/setup.sh` into `<repo>/.venv-mcap`) against our captures: it decodes
//! every message of every channel with the schemas embedded in the file, and its per-channel
//! counts and `monotonic_ns` sums must equal ours. A missing venv FAILS the test unless
//! `HRC_SKIP_INTEROP=1`, which prints "skipped: ..." instead (through the including test's
//! `rerun` module: `#[path = "common/rerun.rs"] mod rerun;`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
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
pub fn require_reader() -> Option<PathBuf> {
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
        crate::rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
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
            "hrc.capture.v1.HandoverCycle" => pb::HandoverCycle::decode(d).unwrap().monotonic_ns,
            _ => 0,
        };
        let s = out.entry(m.channel.topic.clone()).or_insert(0u64);
        *s = s.wrapping_add(mono);
    }
    out
}

/// Runs the Python reader on `path` and checks it against our reader: same channels, schemas,
/// counts (also in the summary), every message decoded, equal `monotonic_ns` sums; at least
/// `min_channels` channels. Returns the topics Python saw.
pub fn check_every_channel(py: &Path, path: &Path, min_channels: usize) -> Vec<String> {
    let out = Command::new(py)
        .arg(repo_root().join("scripts/peers/mcap/read_capture.py"))
        .arg(path)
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

    let ours = inspect_file(path).unwrap();
    let sums = monotonic_sums(&std::fs::read(path).unwrap());
    assert!(
        ours.channels.len() >= min_channels,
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
    py_channels.keys().cloned().collect()
}
