//! `bridge replay FILE.mcap`: re-runs the experiment's controller offline on the inputs a
//! capture recorded and checks every output bit for bit against the recording
//! ([`transport::replay`](super::transport::replay), [`handover::replay`](super::handover::replay)).

use std::path::Path;

use anyhow::{Context, Result, bail};

pub use crate::bitcompare::{Mismatch, ReplayReport};

/// Replays the capture held in `bytes`, whichever experiment recorded it. Errors (exit code 2)
/// when the file is not a readable capture; mismatches are in the report.
pub fn replay_bytes(bytes: &[u8]) -> Result<ReplayReport> {
    if !bytes.starts_with(mcap::MAGIC) {
        bail!("not an MCAP file (no MCAP magic at the start)");
    }
    if super::handover::replay::is_handover_capture(bytes) {
        super::handover::replay::replay_handover_bytes(bytes)
    } else {
        super::transport::replay::replay_transport_bytes(bytes)
    }
}

/// Reads and replays `path` (the `bridge replay` command).
pub fn replay_file(path: &Path) -> Result<ReplayReport> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading capture {}", path.display()))?;
    replay_bytes(&bytes).with_context(|| format!("replaying {}", path.display()))
}
