//! Foxglove's reference Python reader opens a closed-loop `bridge run` transport capture and
//! decodes every message of every channel (see `python_reader`); the handover capture gets the
//! same check in `run_handover.rs`.

mod common;
mod python_reader;
#[path = "common/rerun.rs"]
mod rerun;

#[test]
fn the_python_mcap_reader_decodes_every_channel() {
    let Some(py) = python_reader::require_reader() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("bridge-capture-python-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    common::closed_loop_capture(&path, "capture_python.toml");
    let topics = python_reader::check_every_channel(&py, &path, 12);
    for topic in [
        "/raw/netft/rx",
        "/raw/sawyer/tx",
        "/transport/cycle",
        "/sawyer/right_hand_pose",
        "/tf",
    ] {
        assert!(topics.iter().any(|t| t == topic), "{topic}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
