//! The two experiments `bridge` runs, as sibling modules over one shared core:
//! - [`transport`]: paper B's cooperative transport on a Sawyer (velocity commands every 20 ms,
//!   the RT loop clocked by a timer);
//! - [`handover`]: paper A's handover on a Franka Panda (torques at 1 kHz, the RT loop clocked
//!   by the robot's state stream).
//!
//! Each has its device wiring (`mod.rs`), its pure cycle core (`cycle.rs`), the codec between
//! its cycle records and the capture's protobuf (`record.rs`, used by the recorder and by
//! replay), its bit-exact replay (`replay.rs`), its demo scenario (`demo.rs`) and its lock-step
//! virtual-time harness (`lockstep.rs`). Shared here: run options and report, the capture
//! start, signal handling and the I/O runtime; in [`record`] the recorder's tap and timing
//! core; in [`replay`] the `bridge replay` entry; in [`lockstep`] the virtual clock's
//! constants and host-stall model; in [`scenario`] the outcome table of both demos.
//!
//! The configuration is parsed into a typed [`crate::config::Experiment`], so a
//! Sawyer with the handover controller cannot reach [`run`].
//!
//! Ctrl-C / SIGTERM, the end of `--seconds` and every safety fault bring the robot to a safe
//! stop and end the run; the capture is then finalised.

pub mod handover;
pub mod lockstep;
pub mod record;
pub mod replay;
pub mod runtime;
pub mod scenario;
pub mod transport;

use std::path::Path;

use anyhow::Result;

use crate::config::{Experiment, LoadedConfig};
pub use runtime::{EXIT_SAFETY_STOP, RING_CAPACITY, RunOptions, RunReport, TAP_BYTES};

/// Runs the experiment described by `loaded` until a stop: paper B's transport on a Sawyer
/// ([`transport::run_transport`]) or paper A's handover on a Franka
/// ([`handover::run_handover`]).
pub fn run(loaded: &LoadedConfig, opts: RunOptions) -> Result<RunReport> {
    match loaded.experiment()? {
        Experiment::Transport(setup) => transport::run_transport(loaded, setup, opts),
        Experiment::Handover(setup) => handover::run_handover(loaded, setup, opts),
    }
}

/// Loads `path` and runs it (the `bridge run` command).
pub fn run_file(path: &Path, opts: RunOptions) -> Result<RunReport> {
    let loaded = crate::config::load(path)?;
    run(&loaded, opts)
}
