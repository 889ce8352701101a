//! The MCAP capture: every record written comes back decoded, and after a crash (no summary
//! written) every flushed chunk is still readable.

use bridge::capture::{Capture, CaptureOptions, pb, raw_topic, wall_time};
use prost::Message;

fn run_info() -> pb::RunInfo {
    pb::RunInfo {
        wall_time: Some(wall_time(1_765_000_000_000_000_000)),
        software_version: "test".into(),
        config_toml: "[robot]\nkind = \"sawyer\"\n".into(),
        realtime_granted: false,
        realtime_refusals: vec!["SCHED_FIFO refused: test".into()],
        ..Default::default()
    }
}

fn frame(i: u64) -> pb::RawFrame {
    pb::RawFrame {
        monotonic_ns: 1_000_000 * i,
        wall_time: Some(wall_time(1_765_000_000_000_000_000 + 1_000_000 * i)),
        device: "netft".into(),
        transport: "udp".into(),
        direction: if i % 2 == 0 {
            pb::Direction::Rx as i32
        } else {
            pb::Direction::Tx as i32
        },
        peer: "127.0.0.1:49152".into(),
        data: (0..36).map(|b| (b as u64 + i) as u8).collect(),
    }
}

fn read_all(bytes: &[u8]) -> (Vec<(String, Vec<u8>)>, Option<String>) {
    let mut out = Vec::new();
    let mut error = None;
    for m in mcap::MessageStream::new(bytes).expect("mcap header") {
        match m {
            Ok(m) => out.push((m.channel.topic.clone(), m.data.into_owned())),
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    (out, error)
}

#[test]
fn everything_written_is_read_back() {
    let dir = std::env::temp_dir().join(format!("hrc-capture-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("full.mcap");
    let mut cap = Capture::create(&path, &CaptureOptions::default(), &run_info()).unwrap();
    for i in 0..1000 {
        cap.raw_frame(&frame(i)).unwrap();
    }
    cap.safety_event(&pb::SafetyEvent {
        monotonic_ns: 5,
        wall_time: Some(wall_time(1_765_000_001_000_000_000)),
        reason: "stale_input".into(),
        detail: "netft 62 ms > 50 ms".into(),
        action: "ramp_to_zero".into(),
    })
    .unwrap();
    let summary = cap.finish().unwrap();
    assert_eq!(
        summary.messages[&raw_topic("netft", pb::Direction::Rx)],
        500
    );
    assert_eq!(
        summary.messages[&raw_topic("netft", pb::Direction::Tx)],
        500
    );

    let bytes = std::fs::read(&path).unwrap();
    let (messages, error) = read_all(&bytes);
    assert_eq!(error, None);
    assert_eq!(messages.len(), 1 + 1000 + 1);
    assert_eq!(messages[0].0, "/run_info");
    let info = pb::RunInfo::decode(messages[0].1.as_slice()).unwrap();
    assert_eq!(info.realtime_refusals.len(), 1);
    let raw: Vec<pb::RawFrame> = messages
        .iter()
        .filter(|(t, _)| t.starts_with("/raw/"))
        .map(|(_, d)| pb::RawFrame::decode(d.as_slice()).unwrap())
        .collect();
    assert_eq!(raw.len(), 1000);
    assert!(raw.iter().enumerate().all(|(i, f)| *f == frame(i as u64)));
    let safety = messages.iter().find(|(t, _)| t == "/safety").unwrap();
    assert_eq!(
        pb::SafetyEvent::decode(safety.1.as_slice()).unwrap().reason,
        "stale_input"
    );
    // Chunked, zstd-compressed and indexed: the summary lists every chunk.
    let index = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    assert!(!index.chunk_indexes.is_empty());
    assert!(index.chunk_indexes.iter().all(|c| c.compression == "zstd"));
    assert_eq!(index.stats.map(|s| s.message_count), Some(1002));
    assert_eq!(summary.file_bytes, bytes.len() as u64);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn flushed_chunks_survive_a_crash() {
    let dir = std::env::temp_dir().join(format!("hrc-capture-crash-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("crash.mcap");
    let opts = CaptureOptions {
        chunk_size: 4096,
        compress: true,
    };
    let mut cap = Capture::create(&path, &opts, &run_info()).unwrap();
    for i in 0..300 {
        cap.raw_frame(&frame(i)).unwrap();
    }
    cap.flush().unwrap();
    for i in 300..310 {
        cap.raw_frame(&frame(i)).unwrap();
    }
    // "SIGKILL" now: the file has no summary and maybe a partial chunk. Read it as it is.
    let bytes = std::fs::read(&path).unwrap();
    std::mem::forget(cap);
    let (messages, _truncation_error) = read_all(&bytes);
    let raw = messages
        .iter()
        .filter(|(t, _)| t.starts_with("/raw/"))
        .count();
    assert!(raw >= 300, "only {raw} of the 300 flushed frames survived");
    let _ = std::fs::remove_dir_all(&dir);
}
